"""One optimiser step of the training objective, shared by pre-training and fine-tuning.

batch -> `flow_matching_loss` -> backward -> gradient clipping -> AdamW -> EMA (with a warm-up). The optimiser
is configured from the model (`configure_optimizer`: weight decay on weight matrices only); callers override
its settings, so fine-tuning keeps its own measured ones (`morphik.learn.finetune.FINETUNE_OPTIMIZER`).
"""
from __future__ import annotations

import copy
from typing import Any, Callable, Optional

import torch

from ..tokens import ChainTensors
from .config import LossConfig
from .loss import flow_matching_loss

__all__ = ["optimizer_groups", "configure_optimizer", "update_ema", "ema_decay_at", "ema_copy", "TrainStep",
           "OPTIMIZER_DEFAULTS", "Objective"]

Objective = Callable[[torch.nn.Module, ChainTensors, torch.Tensor, torch.Tensor, torch.Generator],
                     tuple[torch.Tensor, dict]]
"""`objective(net, chains, targets (B,4,4), theta (B,9), generator) -> (scalar loss, parts as floats)`."""

OPTIMIZER_DEFAULTS = {"lr": 5.4e-4, "weight_decay": 0.01, "betas": (0.9, 0.99)}
"""AdamW settings of pre-training (`TrainConfig` supplies `lr` and `weight_decay`)."""


def optimizer_groups(model: torch.nn.Module, weight_decay: float, lr_mults: Optional[dict] = None) -> list[dict]:
    """AdamW parameter groups: `weight_decay` on weight matrices and embeddings (dim >= 2), none on biases
    and norms. The order is fixed (decayed group first, parameters in `named_parameters` order), so an
    optimiser state saved by a run loads into a new optimiser of the same model. `lr_mults` {name prefix:
    factor}: the parameters under a prefix take their own pair of groups, at `factor` times the learning rate
    (`group["lr_mult"]`, which `TrainStep.set_lr` applies), after the others."""
    def mult(name: str) -> float:
        return next((f for prefix, f in (lr_mults or {}).items() if name.startswith(prefix)), 1.0)

    groups = []
    for factor in [1.0] + sorted({float(f) for f in (lr_mults or {}).values()} - {1.0}):
        named = [(n, p) for n, p in model.named_parameters() if mult(n) == factor]
        if not named and factor != 1.0:
            continue
        groups += [{"params": [p for _, p in named if p.dim() >= 2], "weight_decay": weight_decay, "lr_mult": factor},
                   {"params": [p for _, p in named if p.dim() < 2], "weight_decay": 0.0, "lr_mult": factor}]
    return groups


def configure_optimizer(model: torch.nn.Module, **overrides: Any) -> torch.optim.AdamW:
    """The model's AdamW: `OPTIMIZER_DEFAULTS` updated with `overrides` (lr, weight_decay, betas, eps, ...;
    `lr_mults` goes to `optimizer_groups`)."""
    settings = {**OPTIMIZER_DEFAULTS, **overrides}
    weight_decay = settings.pop("weight_decay")
    groups = optimizer_groups(model, weight_decay, settings.pop("lr_mults", None))
    for g in groups:
        g["lr"] = settings["lr"] * g["lr_mult"]
    return torch.optim.AdamW(groups, **settings)


@torch.no_grad()
def update_ema(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model over every parameter, in two foreach kernels (on the CPU the
    same numbers, bit for bit, as parameter by parameter)."""
    ema_params = list(ema.parameters())
    torch._foreach_mul_(ema_params, decay)
    torch._foreach_add_(ema_params, [p.detach() for p in model.parameters()], alpha=1 - decay)


def ema_decay_at(step: int, decay: float) -> float:
    """The EMA's decay at step `step` of its life: `min(decay, (1 + step) / (10 + step))`, a warm-up that lets
    the first steps move it fast."""
    return min(decay, (1 + step) / (10 + step))


def ema_copy(model: torch.nn.Module) -> torch.nn.Module:
    """A frozen copy of `model` in eval mode, to hold its exponential moving average."""
    ema = copy.deepcopy(model).eval()
    ema.requires_grad_(False)
    return ema


class TrainStep:
    """The model, its EMA and its optimiser, and `__call__`: one step on a batch.

    Args:
        model: the network being trained (its parameters get the gradients).
        loss: the objective's weights. draws: (noise, t) pairs per target.
        grad_clip: clip the gradient norm to this. ema_decay: the EMA's decay after its warm-up
            (`min(ema_decay, (1 + k) / (10 + k))` at step k).
        bf16: bf16 autocast for the network.
        optimizer: overrides of `OPTIMIZER_DEFAULTS` for `configure_optimizer`.
        ema: the EMA model (default: a frozen copy of `model`).
        net: what the loss calls, e.g. a `DistributedDataParallel` wrapper of `model` (default: `model`).
        objective: another training objective (`Objective`) in place of `flow_matching_loss` with `loss`,
            `draws` and `bf16` (e.g. `training.anchored` for one-step networks).
    """

    def __init__(self, model: torch.nn.Module, loss: Optional[LossConfig] = None, draws: int = 4,
                 grad_clip: float = 1.0, ema_decay: float = 0.999, bf16: bool = False,
                 optimizer: Optional[dict] = None, ema: Optional[torch.nn.Module] = None,
                 net: Optional[torch.nn.Module] = None, objective: Optional[Objective] = None):
        self.model = model
        self.net = net if net is not None else model
        self.ema = ema if ema is not None else ema_copy(model)
        self.opt = configure_optimizer(model, **(optimizer or {}))
        self.loss = loss or LossConfig()
        self.draws, self.grad_clip, self.ema_decay, self.bf16 = draws, grad_clip, ema_decay, bf16
        self.objective = objective or self.flow_matching

    def flow_matching(self, net: torch.nn.Module, chains: ChainTensors, targets: torch.Tensor, theta: torch.Tensor,
                      generator: torch.Generator) -> tuple[torch.Tensor, dict]:
        """The default objective: `flow_matching_loss` with this step's `loss`, `draws` and `bf16`."""
        return flow_matching_loss(net, chains, targets, theta, self.loss, draws=self.draws, generator=generator,
                                  bf16=self.bf16)

    def set_lr(self, lr: float) -> None:
        """The learning rate of every parameter group from now on (times the group's `lr_mult`)."""
        for group in self.opt.param_groups:
            group["lr"] = lr * group.get("lr_mult", 1.0)

    def __call__(self, batch: tuple[ChainTensors, torch.Tensor, torch.Tensor], generator: torch.Generator,
                 step: int, as_tensors: bool = False) -> dict:
        """One step on `batch = (chains, targets, theta)`, the `step`-th of this EMA (its warm-up counts steps).

        Returns the objective's parts (flow matching: floats loss, fm, pos, ori) and `grad_norm` (before
        clipping): a float, or with `as_tensors` a tensor (no device sync in the step; distillation logs it
        every few steps).
        """
        chains, targets, theta = batch
        value, parts = self.objective(self.net, chains, targets, theta, generator)
        self.opt.zero_grad(set_to_none=True)
        value.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.grad_clip)
        self.opt.step()
        update_ema(self.ema, self.model, ema_decay_at(step, self.ema_decay))
        return {**parts, "grad_norm": grad_norm.detach() if as_tensors else float(grad_norm)}
