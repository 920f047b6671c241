"""`morphik distill`: distil the flow model into the one-step student (`morphik.learn.distill`), as a new run,
a resumed one (`--resume`, exactly) or one started from a student export (`--init-from`, a fresh optimiser).

    morphik distill --name morphik-cpu-fast --teacher models/morphik-cpu-xs.pt   # new run
    morphik distill --name morphik-cpu-fast --resume                              # continue exactly
    torchrun --nproc_per_node 2 scripts/distill.py ...                            # DDP (gloo on CPU)
"""
from __future__ import annotations

import argparse
import json
import logging
import os
from typing import Optional, Sequence

from . import Parser, UsageError, main_of


def build_parser(prog: str = "morphik distill") -> Parser:
    from ..learn.onestep import ONESTEP_PRESETS

    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--name", default="morphik-cpu-fast", help="run name: runs/<name>/ and the export models/<name>.pt")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--export", default=None, help="export path (default models/<name>.pt; 'none' to skip)")
    ap.add_argument("--resume", action="store_true", help="continue runs/<name>/last.pt exactly")
    ap.add_argument("--init-from", default=None, metavar="EXPORT",
                    help="start a new run from a student export: its weights, recipe, progress and held-out "
                         "history, a fresh optimiser (warm-up again); flags given here override its recipe")
    ap.add_argument("--preset", choices=list(ONESTEP_PRESETS), default=None)
    ap.add_argument("--teacher", default=None, help="the flow model to distil (an export or last.pt)")
    ap.add_argument("--teacher-steps", type=int, default=None)
    ap.add_argument("--targets-per-step", type=int, default=None)
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--warmup-steps", type=int, default=None)
    ap.add_argument("--lr-decay-start", type=int, default=None, help="step where a linear LR decay begins")
    ap.add_argument("--lr-decay-steps", type=int, default=None, help="steps of the decay to lr * --lr-final")
    ap.add_argument("--lr-final", type=float, default=None)
    ap.add_argument("--refine-lr-mult", type=float, default=None,
                    help="the refinement stage's learning rate, in multiples of --lr (a stage grown by morphik widen)")
    ap.add_argument("--lambda-fk", type=float, default=None)
    ap.add_argument("--lambda-d", type=float, default=None, help="weight of the MSE to the teacher's map")
    ap.add_argument("--lambda-wta", type=float, default=None,
                    help="weight of the FK loss on each target's best draw (winner takes all)")
    ap.add_argument("--w-ori", type=float, default=None)
    ap.add_argument("--teacher-polish", type=int, default=None,
                    help="DLS steps on the teacher's endpoints before they become the student's targets (CPU)")
    ap.add_argument("--teacher-exact", action=argparse.BooleanOptionalAction, default=None,
                    help="with --teacher-polish: the MSE only on polished endpoints in spec (1e-3 of reach, 1 deg)")
    ap.add_argument("--self-polish", type=int, default=None,
                    help="DLS steps on the student's own outputs: the targets of --lambda-self (CPU)")
    ap.add_argument("--lambda-self", type=float, default=None,
                    help="weight of the MSE to the student's own outputs after --self-polish DLS steps")
    ap.add_argument("--pool", type=int, default=None, help="training robots (0: the whole train split)")
    ap.add_argument("--zoo-per-class", type=int, default=None,
                    help="zoo robots per DoF class (0: the zoo's default; small values for smoke runs)")
    ap.add_argument("--straight-share", type=float, default=None,
                    help="share of training robots drawn straight (zero configurations near the first axis, as "
                         "Jaco's; results/orientation.md, section 15); the held-out split stays the default zoo")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default=None, help="'auto' (CUDA when available), 'cpu', 'cuda', 'cuda:1', ...")
    ap.add_argument("--data", choices=("auto", "online", "device"), default=None,
                    help="online: CPU draws with the C++ filter; device: draws, torch filter and FK on the device")
    ap.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None, help="bf16 autocast")
    ap.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                    help="torch.compile the student's training forward and the teacher's map")
    ap.add_argument("--eval-every", type=int, default=None, help="steps between held-out evaluations")
    ap.add_argument("--eval-robots", type=int, default=None)
    ap.add_argument("--log-every", type=int, default=None, help="steps between metrics lines (and time checks)")
    ap.add_argument("--ckpt-every", type=float, default=None, help="minutes between last.pt writes")
    ap.add_argument("--export-every", type=float, default=None, help="minutes between exports (and curve PNGs)")
    ap.add_argument("--curve", default=None, help="learning-curve PNG written with every export ('none': skip)")
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop and checkpoint after this long")
    ap.add_argument("--stop-at", type=float, default=0.0, help="stop and checkpoint at this time.time() value")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--no-progress", action="store_true")
    return ap


def run(a) -> int:
    from ..learn.distill import RUN_FIELDS, DistillConfig, distill

    if a.resume and a.init_from:
        raise UsageError("--resume continues a run; --init-from starts a new one: give one of them")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    run_dir = os.path.join(a.runs, a.name)
    if a.resume:
        from ..learn.checkpoint import load_state
        cfg = DistillConfig.from_dict(load_state(os.path.join(run_dir, "last.pt"))["train_config"])
    else:
        cfg = DistillConfig()
        if a.init_from:
            from ..learn.checkpoint import load_state
            cfg = DistillConfig.from_dict(load_state(a.init_from).get("train_config") or {})
            fresh = DistillConfig()
            for key in RUN_FIELDS:   # where and how this run runs is not the recipe: back to the defaults
                setattr(cfg, key, getattr(fresh, key))
            cfg.init_from = a.init_from
        cfg.export_path = os.path.join("models", f"{a.name}.pt")
    cfg.run_dir = run_dir
    if a.export is not None:
        cfg.export_path = None if a.export == "none" else a.export
    if a.curve is not None:
        cfg.curve_path = None if a.curve == "none" else a.curve
    for flag, key in (("preset", "preset"), ("teacher", "teacher"), ("teacher_steps", "teacher_steps"),
                      ("targets_per_step", "targets_per_step"), ("draws", "draws"), ("lr", "lr"),
                      ("warmup_steps", "warmup_steps"), ("lr_decay_start", "lr_decay_start"),
                      ("lr_decay_steps", "lr_decay_steps"), ("lr_final", "lr_final"), ("refine_lr_mult", "refine_lr_mult"), ("lambda_fk", "lambda_fk"), ("w_ori", "w_ori"), ("lambda_d", "lambda_d"),
                      ("lambda_wta", "lambda_wta"), ("teacher_polish", "teacher_polish"),
                      ("teacher_exact", "teacher_exact"), ("self_polish", "self_polish"),
                      ("lambda_self", "lambda_self"),
                      ("pool", "pool"), ("zoo_per_class", "zoo_per_class"), ("straight_share", "straight_share"), ("steps", "steps"),
                      ("threads", "threads"), ("device", "device"), ("data", "data"), ("compile", "compile"),
                      ("bf16", "bf16"), ("eval_every", "eval_every_steps"),
                      ("eval_robots", "eval_robots"), ("log_every", "log_every"), ("ckpt_every", "ckpt_every_minutes"),
                      ("export_every", "export_every_minutes"), ("seed", "seed")):
        if getattr(a, flag) is not None:
            setattr(cfg, key, getattr(a, flag))
    out = distill(cfg, resume=a.resume, max_minutes=a.max_minutes, progress=not a.no_progress, stop_at=a.stop_at)
    if int(os.environ.get("RANK", 0)) == 0:
        print(json.dumps({"progress": out["progress"], "stop": out["stop"], "metrics": out["metrics"],
                          "device": out["device"], "data": out["data"]}))
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik distill") -> int:
    return main_of(build_parser, run, argv, prog)
