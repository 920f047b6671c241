"""Train (or resume) a MorphIK model on the zoo's training robots.

    morphik train --preset cpu-xs --name morphik-cpu-xs            # new run in runs/morphik-cpu-xs
    morphik train --name morphik-cpu-xs --resume                   # continue it exactly
    morphik train --name morphik-cpu-xs --init-from models/morphik-cpu-xs.pt   # new machine, fresh optimiser
    torchrun --nproc_per_node 2 scripts/train.py ...               # DDP (gloo on CPU, NCCL on CUDA)

The run writes runs/<name>/last.pt (full resume state), runs/<name>/metrics.jsonl, and exports
models/<name>.pt (EMA weights, fp16, config, metrics) every few minutes and on SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
from typing import Optional, Sequence

from . import Parser, main_of, nonnegative_int, positive_int


def build_parser(prog: str = "morphik train") -> argparse.ArgumentParser:
    from ..learn.model import MODEL_PRESETS

    ap = Parser(prog=prog, description=__doc__)
    # defaults live in TrainConfig; flags given here override them (and the stored config on --resume)
    ap.add_argument("--preset", choices=list(MODEL_PRESETS), default=None)
    ap.add_argument("--name", default=None, help="run name: runs/<name>/ and models/<name>.pt")
    ap.add_argument("--runs", default="runs", help="folder for run directories")
    ap.add_argument("--export", default=None, help="export path (default models/<name>.pt; 'none' to skip)")
    ap.add_argument("--resume", action="store_true", help="continue runs/<name>/last.pt exactly")
    ap.add_argument("--init-from", default=None, help="start from an exported model with a fresh optimiser")
    ap.add_argument("--steps", type=positive_int, default=None, help="total steps (sets the LR schedule)")
    ap.add_argument("--targets-per-step", type=positive_int, default=None)
    ap.add_argument("--draws", type=positive_int, default=None, help="(noise, t) pairs per encoded target")
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--bf16", type=int, choices=(0, 1), default=None, help="bf16 autocast (FK and output in fp32)")
    ap.add_argument("--curriculum", default=None, help='JSON list of [pool, budget], e.g. "[[64,5],[512,6],[0,0]]"')
    ap.add_argument("--curriculum-unit", choices=("minutes", "steps", "msamples"), default=None)
    ap.add_argument("--w-ori", type=float, default=None, help="orientation weight omega_o (omega_p stays 5)")
    ap.add_argument("--threads", type=nonnegative_int, default=None, help="torch threads per process")
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop and checkpoint after this long")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--device", default=None)
    ap.add_argument("--no-progress", action="store_true")
    return ap


def run(a: argparse.Namespace) -> int:
    from ..learn.checkpoint import load_state
    from ..learn.training import TrainConfig, train
    from . import UsageError

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    name = a.name or (f"morphik-{a.preset}" if a.preset else "morphik-cpu-xs")
    run_dir = os.path.join(a.runs, name)
    if a.resume:
        cfg = TrainConfig.from_dict(load_state(os.path.join(run_dir, "last.pt"))["train_config"])
    else:
        cfg = TrainConfig(preset=a.preset or "cpu-xs")
    cfg.name, cfg.run_dir = name, run_dir
    if a.export is not None:
        cfg.export_path = None if a.export == "none" else a.export
    elif not a.resume:
        cfg.export_path = os.path.join("models", f"{name}.pt")
    for flag in ("steps", "targets_per_step", "draws", "lr", "curriculum_unit", "threads", "seed"):
        if getattr(a, flag) is not None:
            setattr(cfg, flag, getattr(a, flag))
    if a.bf16 is not None:
        cfg.bf16 = bool(a.bf16)
    if a.curriculum is not None:
        try:
            cfg.curriculum = json.loads(a.curriculum)
        except ValueError as e:
            raise UsageError(f"--curriculum is not JSON: {e}") from None
    if a.w_ori is not None:
        cfg.loss.w_ori = a.w_ori
    if a.no_progress:
        cfg.progress = False
    out = train(cfg, resume=a.resume, init_from=a.init_from, max_minutes=a.max_minutes, device=a.device)
    if int(os.environ.get("RANK", 0)) == 0:
        print(json.dumps({"progress": out["progress"], "stop": out["stop"],
                          "metrics": {k: v for k, v in out["metrics"].items() if not isinstance(v, list)}}))
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik train") -> int:
    return main_of(build_parser, run, argv, prog)
