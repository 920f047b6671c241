"""The paper's Table IV on this CPU: fine-tuning the pretrained model to one real robot vs training from scratch.

Eight real robots are picked with a fixed seed (two per DoF class). For each, one run continues the pretrained
model on that robot alone and one trains the same architecture from random weights; both are evaluated on the
same 256 targets (raw best-of-16, mean position error in % of reach and orientation error in degrees) after
0, 50, 300, 1000 and 3000 steps (`--long` adds 20,000), with the wall time. The last column gives the CPU
minutes the pretrained run needed to bring the raw mean error under the paper's generalist level
(4% of reach and 3.2 degrees), if it got there.

    morphik finetune                      # the full table (long on 2 cores); or python scripts/finetune.py
    morphik finetune --robots 2 --steps 0 50 300   # a quick look
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

import numpy as np

from . import Parser, main_of, nonnegative_int, positive_int

GENERALIST = (4.0, 3.2)  # the paper's raw mean on real robots: % of reach, degrees


def pick_robots(count: int, seed: int) -> list:
    """`count` catalogue robots, an equal share per DoF class, chosen with a fixed seed."""
    from .. import robots

    rng = np.random.default_rng(seed)
    per = max(1, count // 4)
    out = []
    for dof in (6, 7, 8, 9):
        entries = robots.catalogue(dofs=(dof,))
        out += [entries[i] for i in sorted(rng.choice(len(entries), size=min(per, len(entries)), replace=False))]
    return out[:count]


def raw_errors(entry, model, net, T: np.ndarray) -> tuple[float, float]:
    """Mean raw best-of-16 position (% of reach) and orientation (deg) errors of `net` on targets T."""
    from ..solve.solver import Solver, SolverOptions

    solver = Solver(model, entry.tip, base=entry.base, checkpoint=net, options=SolverOptions(seed=1))
    r = solver.solve(T, samples=16, polish_steps=0)
    return float(np.mean(r.position_error) / solver.chain.reach * 100), float(np.degrees(np.mean(r.orientation_error)))


def paper_rows() -> dict:
    """The paper's Table IV rows keyed by step count ({} when the tables are not available)."""
    from ..bench import paper_tables

    rows = paper_tables().get("table4_finetune_8_real_robots", [])
    return {int(r["steps"]): r for r in rows}


def build_parser(prog: str = "morphik finetune") -> argparse.ArgumentParser:
    from ..learn.finetune import ADAPT_BATCH_SIZE, ADAPT_LR

    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--checkpoint", default=None, help="pretrained checkpoint (default: the shipped one)")
    ap.add_argument("--robots", type=positive_int, default=8)
    ap.add_argument("--steps", type=nonnegative_int, nargs="+", default=[0, 50, 300, 1000, 3000])
    ap.add_argument("--long", action="store_true", help="also 20,000 steps")
    ap.add_argument("--targets", type=positive_int, default=256)
    ap.add_argument("--batch-size", type=positive_int, default=ADAPT_BATCH_SIZE)
    ap.add_argument("--lr", type=float, default=ADAPT_LR)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/table4_finetune.md")
    return ap


def run(args: argparse.Namespace, argv: Optional[Sequence[str]] = None) -> int:
    import torch

    from ..learn.checkpoint import load_checkpoint
    from ..bench import display_command
    from ..learn.finetune import FineTuner
    from ..learn.model import MorphIK
    from ..solve.solver import Solver

    steps = sorted(set(args.steps + ([20000] if args.long else [])))
    pretrained = load_checkpoint(args.checkpoint)
    chosen = pick_robots(args.robots, args.seed)
    print("robots:", ", ".join(f"{e.name} ({e.dof})" for e in chosen), flush=True)
    table = {s: {"pre": [], "scratch": [], "t_pre": [], "t_scratch": []} for s in steps}
    minutes_to_generalist = {}
    for e in chosen:
        model = e.pinocchio_model()
        solver = Solver(model, e.tip, base=e.base, checkpoint=pretrained)
        T = solver.chain.fk(solver.chain.random_q(args.targets, np.random.default_rng(args.seed)))
        torch.manual_seed(args.seed)
        scratch = MorphIK(pretrained.config)
        for kind, net in (("pre", pretrained), ("scratch", scratch)):
            tuner = FineTuner(net, solver.packed, batch_size=args.batch_size, lr=args.lr, seed=args.seed, name=e.name)
            for s in steps:
                tuner.run(s - tuner.steps_done, progress=True)
                pos, ori = raw_errors(e, model, tuner.ema if s > 0 else net, T)
                table[s][kind].append((pos, ori))
                table[s]["t_" + kind].append(tuner.seconds)
                if kind == "pre" and e.name not in minutes_to_generalist and pos < GENERALIST[0] and ori < GENERALIST[1]:
                    minutes_to_generalist[e.name] = tuner.seconds / 60
                print(f"{e.name:32s} {kind:8s} {s:6d} steps {tuner.seconds:7.1f} s  pos {pos:6.2f}%  ori {ori:6.2f} deg", flush=True)
    paper = paper_rows()
    lines = ["| steps | time (this CPU) | pretrained pos [%] | pretrained ori [deg] | scratch pos [%] | scratch ori [deg] | paper pretrained pos / ori (GPU time) | paper scratch pos / ori |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in steps:
        pre, scr = np.array(table[s]["pre"]), np.array(table[s]["scratch"])
        p = paper.get(s, {})
        pp = f"{p['pretrained_pos_pct']} / {p['pretrained_ori_deg']} ({p['time']})" if p else "-"
        ps = f"{p['scratch_pos_pct']} / {p['scratch_ori_deg']}" if p else "-"
        lines.append(f"| {s} | {np.mean(table[s]['t_pre']):.1f} s | {pre[:, 0].mean():.2f} | {pre[:, 1].mean():.2f} | "
                     f"{scr[:, 0].mean():.2f} | {scr[:, 1].mean():.2f} | {pp} | {ps} |")
    lines += ["", f"CPU minutes for the pretrained run to reach the generalist level ({GENERALIST[0]}% / {GENERALIST[1]} deg):"]
    for e in chosen:
        m = minutes_to_generalist.get(e.name)
        lines.append(f"- {e.name} ({e.dof}-DoF): " + (f"{m:.2f} min" if m is not None else f"not within {steps[-1]} steps"))
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    cmd = display_command("scripts/finetune.py", sys.argv[1:] if argv is None else argv)
    with open(args.out, "w") as f:
        f.write("# Table IV: fine-tuning vs from scratch (raw best-of-16, mean over robots)\n\n"
                f"Command: `{cmd}`\n\n" + text + "\n")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik finetune") -> int:
    return main_of(build_parser, lambda a: run(a, argv), argv, prog)
