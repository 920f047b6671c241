"""Training MorphIK, one module per job, in pipeline order:

- `config`: `LossConfig`, `TrainConfig` (stored in every checkpoint), `learning_rate`;
- `data`: online batches from a robot pool: uniform q, capsule collision filter, torch FK (`OnlineData`);
- `loss`: the flow-matching + FK objective (`flow_matching_loss`); the path and the integrator are `morphik.learn.flow`;
- `step`: one optimiser step shared with fine-tuning (`TrainStep`), the model's AdamW (`configure_optimizer`), EMA;
- `monitor`: the held-out evaluation a run watches (`EvalSet`, `evaluate`);
- `loop`: a run: curriculum, checkpoints, exports, DDP, resume (`train`).
"""
from .config import LossConfig, TrainConfig, learning_rate
from .data import OnlineData, toy_chains
from .loop import train
from .loss import flow_matching_loss, pose_losses, time_gate
from .monitor import EvalSet, evaluate
from .step import TrainStep, configure_optimizer, ema_copy, optimizer_groups, update_ema

__all__ = ["LossConfig", "TrainConfig", "learning_rate", "OnlineData", "toy_chains", "flow_matching_loss",
           "pose_losses", "time_gate", "TrainStep", "configure_optimizer", "optimizer_groups", "update_ema",
           "ema_copy", "EvalSet", "evaluate", "train"]
