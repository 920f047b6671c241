"""The networks and how they learn: torch kinematics and capsules, the flow teacher (`model`, `flow/`), the
one-step prior (`onestep`), checkpoints and their C++ weights file, the training loop (`training/`),
distillation and per-robot fine-tuning. Everything here imports torch; nothing below it does.
"""
