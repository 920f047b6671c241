"""Test-wide settings: one torch thread (the suite's tensors are small, and torch's thread pool stalls badly
when another process holds a core, as on shared CI machines)."""
import torch

torch.set_num_threads(1)
