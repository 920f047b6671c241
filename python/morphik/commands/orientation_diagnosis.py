"""`morphik orientation-diagnosis` (`scripts/orientation_diagnosis.py`): each part of the orientation diagnosis as a subcommand that prints its
markdown tables and writes its numbers to `<out>/<part>.json`."""
from __future__ import annotations

import json
import os
from typing import Optional, Sequence

from ..bench.report import markdown_table
from . import Parser, main_of

__all__ = ["build_parser", "run", "main"]


def _write(out: str, part: str, data) -> None:
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, f"{part}.json"), "w") as f:
        json.dump(data, f, indent=1)


def _f(x: float, fmt: str = ".1f") -> str:
    return format(x, fmt)


def cmd_metric(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.metric import PAPER_P99, PAPER_RANDOM, alpha_fit, dls_rows, random_init_rows

    groups = {"erd": robot_group("erd"), "dev": robot_group("dev"), "heldout": robot_group("heldout", a.per_class)}
    per = {"erd": a.targets, "dev": a.targets, "heldout": a.heldout_targets}
    rows = []
    for key, g in groups.items():
        rows += random_init_rows(g, per[key], seed=a.seed)
    print("### Best of 16 without a model: every init and selection rule, both angles (means; medians in brackets)\n")
    print(markdown_table(
        ["group", "init", "selected by", "pos % reach", "full angle deg", "half-angle deg", "p99 full / half deg"],
        [[r["group"], r["init"], r["select"], f"{r['pos_mean']:.1f} [{r['pos_median']:.1f}]",
          f"{r['ori_full_mean']:.1f} [{r['ori_full_median']:.1f}]", f"{r['ori_half_mean']:.1f} [{r['ori_half_median']:.1f}]",
          f"{r['ori_full_p99']:.1f} / {r['ori_half_p99']:.1f}"] for r in rows]))
    print(f"paper, real: {PAPER_RANDOM['real'][0]}, p99 orientation {PAPER_P99['real']} deg; held-out: "
          f"{PAPER_RANDOM['heldout'][0]}, p99 {PAPER_P99['heldout']} deg (pos %, ori deg)\n")
    fits = {}
    for key, paper_key in (("erd", "real"), ("dev", "real"), ("heldout", "heldout")):
        paper = PAPER_RANDOM[paper_key][0]
        fits[key] = alpha_fit(groups[key], per[key], paper, seed=a.seed)
        print(f"### Selection score position + alpha * orientation [rad], uniform init, {groups[key].name} "
              f"(paper {paper_key}: {paper[0]}% / {paper[1]} deg)\n")
        print(markdown_table(["alpha", "pos %", "full deg", "half deg", "distance (full)", "distance (half)"],
                             [[f"{r['alpha']:g}", _f(r["pos_mean"]), _f(r["ori_full_mean"]), _f(r["ori_half_mean"]),
                               _f(r["dist_full"], ".2f"), _f(r["dist_half"], ".2f")] for r in fits[key]]))
    dls = []
    for key, paper_key in (("erd", "real"), ("heldout", "heldout")):
        for rule in ("pose", "position"):
            dls.append(dls_rows(groups[key], per[key], rule, seed=a.seed))
            dls[-1]["paper"] = PAPER_RANDOM[paper_key]
    print("### Random init with its DLS columns (uniform init; the project's DLS; means)\n")
    hd = ["group", "selected by", "angle"] + [f"{'raw' if c == 0 else f'+{c} DLS'} pos % / deg" for c in (0, 1, 3, 5)]
    body = []
    for r in dls:
        for ang in ("full", "half"):
            body.append([r["group"], r["select"], ang] + [f"{p:.1f} / {o:.1f}" for p, o in zip(r["pos_mean"], r[f"ori_{ang}_mean"])])
        body.append([r["group"], "paper", ""] + [f"{p:.1f} / {o:.1f}" for p, o in r["paper"]])
    print(markdown_table(hd, body))
    return {"rows": rows, "alpha_fit": fits, "dls": dls}


def _load(path: Optional[str]):
    from ..learn.checkpoint import load_checkpoint

    return load_checkpoint(path)


def cmd_evaluate(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.metric import prior_rows

    groups = [robot_group(g, a.per_class) for g in a.groups]
    out = {}
    for ck in a.checkpoints or [None]:
        net = _load(ck)
        label = os.path.basename(ck) if ck else "shipped"
        rows = []
        for g in groups:
            rows += prior_rows(net, g, a.heldout_targets if g.name.startswith("held-out") else a.targets, seed=a.seed)
        out[label] = rows
        if a.distinct:
            from ..bench.orientation.metric import distinct_shapes

            out[label + ":distinct"] = distinct_shapes(net)
            print(f"{label}: sample(n=128) distinct solutions, mean over "
                  f"{out[label + ':distinct']['arms_poses']} poses of the 6/7-DoF example-robot-data arms: "
                  f"{out[label + ':distinct']['distinct_mean']:.1f}\n")
        print(f"### {label}: raw best-of-16 (means; medians in brackets)\n")
        print(markdown_table(["group", "selected by", "pos % reach", "full angle deg", "half-angle deg"],
                             [[r["group"], r["select"], f"{r['pos_mean']:.2f} [{r['pos_median']:.2f}]",
                               f"{r['ori_full_mean']:.1f} [{r['ori_full_median']:.1f}]",
                               f"{r['ori_half_mean']:.1f} [{r['ori_half_median']:.1f}]"] for r in rows]))
    return out


def cmd_rule_weight(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.metric import rule_weight_rows

    net = _load(a.checkpoint)
    rows = []
    for g in (robot_group(x, a.per_class) for x in a.groups):
        rows += rule_weight_rows(net, g, a.heldout_targets if g.name.startswith("held-out") else a.targets, seed=a.seed)
    print("### The prior's best-of-16 picked by position [mm] + w * orientation [deg] (w = 1: the solver's rule)\n")
    print(markdown_table(["group", "w", "raw pos % reach", "raw full angle deg", "half-angle deg", "+3 DLS pos %",
                          "uniform, rule, +3 DLS", "ratio"],
                         [[r["group"], f"{r['weight']:g}", f"{r['pos_mean']:.2f}", f"{r['ori_full_mean']:.1f}",
                           f"{r['ori_half_mean']:.1f}", f"{r['plus3_pos_mean']:.3f}", f"{r['random_plus3_pos_mean']:.3f}",
                           f"{r['plus3_ratio']:.2f}x"] for r in rows]))
    return {"rows": rows}


def cmd_wrist(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.wrist import joint_errors, wrist_resolve

    net = _load(a.checkpoint)
    out = {"resolve": [], "joints": []}
    for g in (robot_group(x, a.per_class) for x in a.groups):
        per = a.heldout_targets if g.name.startswith("held-out") else a.targets
        out["resolve"].append(wrist_resolve(net, g, per, seed=a.seed))
        out["joints"].append(joint_errors(net, g, per, seed=a.seed))
    print("### The last three joints re-solved for orientation alone (position weight 0), the arm joints kept\n")
    body = []
    for r in out["resolve"]:
        for key, label in (("0", "prior's selected draw"), ("_local", "wrist re-solved from the prior's values"),
                           ("_global", "wrist re-solved, best of 16 starts")):
            o, p = r[f"ori{key}"], r[f"pos{key}"]
            mv = r.get(f"move{key}", {"mean": 0.0, "median": 0.0})
            body.append([r["group"], label, f"{o['full_mean']:.1f} [{o['full_median']:.1f}]", f"{o['half_mean']:.1f}",
                         f"{o['under_5deg']:.0%}", f"{p['mean']:.2f} [{p['median']:.2f}]", f"{mv['mean']:.2f} [{mv['median']:.2f}]"])
    print(markdown_table(["group", "configuration", "ori full deg, mean [median]", "half deg", "ori < 5 deg",
                          "pos % reach", "tool moved % reach"], body))
    print("### Joint by joint: the selected draw against the solution DLS converges to from it (mean |delta|)\n")
    body = []
    for r in out["joints"]:
        k = max(i for i, c in enumerate(r["count"]) if c)
        body.append([r["group"], "rad"] + [f"{v:.3f}" if v is not None else "" for v in r["from_tip_rad"][:k + 1]])
        body.append([r["group"], "normalised"] + [f"{v:.3f}" if v is not None else "" for v in r["from_tip_x"][:k + 1]])
    print(markdown_table(["group", "unit", "last joint", "2nd last", "3rd last", "4th", "5th", "6th", "7th", "8th", "9th"],
                         [b + [""] * (11 - len(b)) for b in body]))
    print("### Which joints' errors cause the orientation error (the solution with only those joints at the prior's values)\n")
    print(markdown_table(["group", "joints at the prior's values", "pos % reach", "ori full deg, mean [median]", "targets"],
                         [[r["group"], k, f"{v['pos_mean']:.2f}", f"{v['ori_full_mean']:.1f} [{v['ori_full_median']:.1f}]", v["n"]]
                          for r in out["joints"] for k, v in r["parts"].items()]))
    return out


def cmd_ratio(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.wrist import noise_ratio

    rows = []
    for g in (robot_group(x, a.per_class) for x in a.groups):
        rows += noise_ratio(g, a.targets, seed=a.seed)
    print("### Isotropic joint-space noise: what it costs in position and orientation (means)\n")
    print(markdown_table(["group", "noise in", "sigma", "pos % reach", "ori full deg", "deg per % of reach"],
                         [[r["group"], r["space"], r["sigma"], f"{r['pos_mean']:.2f}", f"{r['ori_full_mean']:.1f}",
                           f"{r['deg_per_pct']:.2f}"] for r in rows]))
    return {"rows": rows}


def cmd_signal(a) -> dict:
    from ..bench.orientation.common import robot_group
    from ..bench.orientation.signal import draw_spread, gradient_split

    out = {"grad": [], "spread": []}
    paths = a.checkpoints or [os.path.join("models", "morphik-cpu-fast.pt")]
    if a.batches > 0:
        from ..robots.zoo import load_zoo

        pool = load_zoo(split="train")
        for p in paths:
            out["grad"].append(gradient_split(p, batches=a.batches, seed=a.seed, pool=pool))
        print("### Gradient norms of the distillation loss's terms (w.r.t. the parameters; recipe weights; fp32; "
              f"{a.batches} batches of 256 targets x 4 draws of the training distribution)\n")
        print(markdown_table(
            ["weights (student samples)", "MSE to teacher", "FK pos", "FK ori", "WTA pos", "WTA ori", "ori / pos (all)",
             "cos(MSE, FK ori)", "cos(pos, ori)", "targets' ori deg: teacher / polished / student"],
            [[f"{os.path.basename(r['checkpoint'])} ({r['samples'] / 1e6:.1f} M)"]
             + [f"{r['grad_norm_weighted'][k]:.4f}" for k in ("mse", "fk_pos", "fk_ori", "wta_pos", "wta_ori")]
             + [f"{(r['grad_norm_weighted']['fk_ori'] + r['grad_norm_weighted']['wta_ori']) / (r['grad_norm_weighted']['fk_pos'] + r['grad_norm_weighted']['wta_pos']):.2f}",
                f"{r['cosine']['mse.fk_ori']:.2f}", f"{r['cosine']['pos_all.ori_all']:.2f}",
                " / ".join(f"{r['target_ori_deg'][k]['mean']:.1f}" for k in ("teacher", "polished", "student"))]
             for r in out["grad"]]))
        print("Per unit weight (norm of the gradient of the bare term):\n")
        print(markdown_table(["weights", "MSE", "FK pos", "FK ori", "WTA pos", "WTA ori"],
                             [[os.path.basename(r["checkpoint"])] + [f"{r['grad_norm_unit'][k]:.4f}" for k in
                              ("mse", "fk_pos", "fk_ori", "wta_pos", "wta_ori")] for r in out["grad"]]))
    if a.polish:
        from ..bench.orientation.signal import target_quality

        out["targets"] = target_quality(tuple(a.polish), seed=a.seed)
        print("### The regression targets: the teacher's 4-step endpoints after k DLS steps (per draw, training "
              "distribution)\n")
        print(markdown_table(["polish steps", "pos % reach, mean [median]", "ori deg, mean [median]",
                              "within 0.1% and 1 deg", "ori < 5 deg", "moved (RMS, normalised)", "ms per 1024 draws"],
                             [[r["polish_steps"], f"{r['pos_mean']:.2f} [{r['pos_median']:.2f}]",
                               f"{r['ori_mean']:.1f} [{r['ori_median']:.1f}]", f"{r['in_spec']:.0%}",
                               f"{r['ori_under_5']:.0%}", f"{r['move_rms_x']:.3f}", f"{r['ms_per_1024']:.1f}"]
                              for r in out["targets"]]))
    net = _load(a.checkpoint)
    for g in (robot_group(x, a.per_class) for x in a.groups):
        for src in (net, None):
            out["spread"].append(draw_spread(src, g, a.heldout_targets if g.name.startswith("held-out") else a.targets,
                                             seed=a.seed))
    print("### The 16 draws of each target (the prior as solve() draws them, and uniform draws for reference; "
          "orientation full angle, deg; means over targets)\n")
    print(markdown_table(["group", "draws", "best", "4th best", "median", "worst", "std over draws", "variance between targets",
                          "targets with every draw > 20 deg", "common-rotation ratio", "angle between two draws",
                          "rank corr(pos, ori)"],
                         [[r["group"], r["source"], f"{r['ori_min']:.1f}", f"{r['ori_q25']:.1f}", f"{r['ori_median']:.1f}",
                           f"{r['ori_max']:.1f}", f"{r['ori_std_within']:.1f}", f"{r['between_share']:.0%}",
                           f"{r['all_over_20']:.0%}", f"{r['common_ratio']:.2f}", f"{r['pairwise_deg']:.1f}",
                           f"{r['rank_corr_pos_ori']:.2f}"] for r in out["spread"]]))
    return out


def cmd_capacity(a) -> dict:
    from ..bench.orientation.capacity import capacity_run

    r = capacity_run(a.robot, minutes=a.minutes, lambda_anchor=a.lambda_anchor, w_pos=a.w_pos, w_ori=a.w_ori,
                     max_steps=a.max_steps, eval_every_s=a.eval_every, checkpoint=a.checkpoint, seed=a.seed)
    print(f"### {a.robot} ({r['dof']}-DoF) alone from the shipped weights: lambda_anchor {a.lambda_anchor:g}, "
          f"w_pos {a.w_pos:g}, w_ori {a.w_ori:g} (raw best-of-16 on {128} fixed targets; EMA)\n")
    print(markdown_table(
        ["step", "train s", "rule: pos % / full deg [median] / half deg", "rule: ori < 5 / > 30 deg",
         "pose score: pos % / full deg", "best ori of 16", "all draws: pos % / deg"],
        [[c["step"], c["train_s"],
          f"{c['rule']['pos_mean']:.2f} / {c['rule']['ori_full_mean']:.1f} [{c['rule']['ori_full_median']:.1f}] / {c['rule']['ori_half_mean']:.1f}",
          f"{c['rule']['ori_under_5']:.0%} / {c['rule'].get('ori_over_30', float('nan')):.0%}", f"{c['pose']['pos_mean']:.2f} / {c['pose']['ori_full_mean']:.1f}",
          f"{c['orientation']['ori_full_mean']:.1f}", f"{c['all']['pos_mean']:.1f} / {c['all']['ori_full_mean']:.1f}"]
         for c in r["curve"]]))
    return r


def cmd_finetune_weights(a) -> dict:
    import numpy as np

    from ..bench.orientation.finetune_weights import finetune_weights, parse_variant

    variants = [parse_variant(v) for v in a.variants]
    rows = finetune_weights(a.robots.split(","), variants, targets=a.targets, distinct_targets=a.distinct_targets,
                            checkpoint=a.checkpoint)
    label = lambda v: ", ".join(f"{k} {x:g}" for k, x in v.items()) or "defaults"  # noqa: E731
    print(f"### Fine-tuning's anchor weights (default budget; raw best-of-16 on {a.targets} targets per arm, "
          f"distinct arm shapes of sample(n=128) on {a.distinct_targets})\n")
    print(markdown_table(
        ["arm", "weights", "before: pos % / ori deg [median]", "after: pos % / ori deg [median]", "s",
         "distinct before -> after"],
        [[r["robot"], label(r["variant"]), "{:.2f} / {:.1f} [{:.1f}]".format(*r["before"]),
          "{:.2f} / {:.1f} [{:.1f}]".format(*r["after"]), f"{r['seconds']:.0f}",
          f"{r['distinct_before']:.1f} -> {r['distinct_after']:.1f}"] for r in rows]))
    means = []
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        means.append([label(v), f"{np.mean([r['after'][0] for r in mine]):.2f}",
                      f"{np.mean([r['after'][1] for r in mine]):.1f} [{np.mean([r['after'][2] for r in mine]):.1f}]",
                      f"{np.mean([r['distinct_before'] for r in mine]):.1f} -> {np.mean([r['distinct_after'] for r in mine]):.1f}"])
    print("\nMeans over the arms:\n")
    print(markdown_table(["weights", "after: pos %", "after: ori deg [median]", "distinct"], means))
    return {"rows": rows}


def cmd_zero_configuration(a) -> dict:
    from ..bench.orientation.zero_configuration import catalogue_rows, generated_rows

    net = _load(a.checkpoint)
    gen = [r for r in generated_rows(net, per_class=a.per_class, targets=a.targets) if not r.get("all")]
    print(f"### Generated robots ({a.per_class} per class, 6 and 7 DoF, {a.targets} targets each) by the distance of "
          "the zero configuration's tip from joint 1's axis\n")
    print(markdown_table(["distance (reach 1)", "robots", "raw pos % reach", "raw ori deg"],
                         [[f"{r['lo']:g}-{r['hi']:g}", r["robots"], _f(r["pos"], ".2f"), _f(r["ori"])] for r in gen]))
    cat = catalogue_rows(net, a.robots.split(","), targets=a.arm_targets)
    print(f"\n### Catalogue arms ({a.arm_targets} targets each)\n")
    print(markdown_table(["arm", "distance", "raw pos % reach", "raw ori deg"],
                         [[r["robot"], _f(r["distance"], ".3f"), _f(r["pos"], ".2f"), _f(r["ori"])] for r in cat]))
    return {"generated": gen, "catalogue": cat}


def cmd_straight(a) -> dict:
    from .. import robots
    from ..bench.orientation.zero_configuration import NEAR_AXIS, straight_rows

    names = a.robots.split(",") if a.robots else [e.name for e in robots.catalogue(sources=["example-robot-data"],
                                                                                      distinct=True)]
    cks = a.checkpoints or [None]
    res = {str(ck): straight_rows(_load(ck), names, per_class=a.per_class, targets=a.targets,
                                  arm_targets=a.arm_targets, seed=a.seed) for ck in cks}
    heads = ["", *[os.path.basename(str(ck)) if ck else "shipped" for ck in cks]]
    first = next(iter(res.values()))

    def cells(pick) -> list[str]:  # one "pos / ori" cell per prior, `pick` choosing the row of each result
        return [f"{_f(pick(v)['pos'], '.2f')} / {_f(pick(v)['ori'])}" for v in res.values()]

    print(f"### Straight generated robots ({a.per_class} per class, 6-9 DoF, {a.targets} targets each; raw pos % / "
          "ori deg) by the zero configuration's tip-to-axis distance\n")
    rows = [[("all" if r.get("all") else f"{r['lo']:g}-{r['hi']:g}") + f" ({r['robots']})",
             *cells(lambda v, k=k: v["generated"][k])] for k, r in enumerate(first["generated"])]
    print(markdown_table(heads, rows))
    print(f"\n### Catalogue arms ({a.arm_targets} targets each; near: distance < {NEAR_AXIS:g})\n")
    rows = [[f"{key} ({first['summary'][key]['arms']} arms)", *cells(lambda v, key=key: v["summary"][key])]
            for key in ("near", "far", "all")]
    rows += [[f"{r['robot']} ({r['distance']:.2f})", *cells(lambda v, j=j: v["catalogue"][j])]
             for j, r in enumerate(first["catalogue"]) if r["distance"] < NEAR_AXIS]
    print(markdown_table(heads, rows))
    return res


def build_parser(prog: str = "morphik orientation-diagnosis") -> Parser:
    """The parser: one subcommand per part of the diagnosis."""
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("--out", default=os.path.join("runs", "orientation"), help="where the JSON numbers go")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=None, help="the prior (default: the shipped one)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("metric", help="what the paper's random-init row means")
    m.add_argument("--targets", type=int, default=64, help="targets per real robot")
    m.add_argument("--heldout-targets", type=int, default=16)
    m.add_argument("--per-class", type=int, default=50, help="held-out robots per DoF class")
    e = sub.add_parser("evaluate", help="raw best-of-16 of priors under every selection rule, both angles")
    e.add_argument("checkpoints", nargs="*", help="exports to evaluate (none: the shipped prior)")
    e.add_argument("--groups", nargs="+", default=["erd", "dev", "heldout"])
    e.add_argument("--targets", type=int, default=32, help="targets per real robot")
    e.add_argument("--heldout-targets", type=int, default=8)
    e.add_argument("--per-class", type=int, default=50)
    e.add_argument("--distinct", action="store_true", help="also sample(n=128)'s distinct solutions (6/7-DoF arms)")
    for name, hlp in (("wrist", "where the error lives"), ("ratio", "orientation per position of joint-space noise")):
        w = sub.add_parser(name, help=hlp)
        w.add_argument("--groups", nargs="+", default=["erd", "dev", "heldout"])
        w.add_argument("--targets", type=int, default=32, help="targets (configurations) per robot")
        w.add_argument("--heldout-targets", type=int, default=8)
        w.add_argument("--per-class", type=int, default=50)
    rw = sub.add_parser("rule-weight", help="check.py model's figures for selection rules weighing orientation more")
    rw.add_argument("--groups", nargs="+", default=["dev", "erd"])
    rw.add_argument("--targets", type=int, default=32, help="targets per real robot")
    rw.add_argument("--heldout-targets", type=int, default=8)
    rw.add_argument("--per-class", type=int, default=50)
    sg = sub.add_parser("signal", help="gradient norms of the loss terms; the spread of the 16 draws")
    sg.add_argument("checkpoints", nargs="*", help="student exports for the gradient split (default: the shipped one)")
    sg.add_argument("--batches", type=int, default=8)
    sg.add_argument("--polish", type=int, nargs="*", default=[], help="also the regression targets after these "
                    "DLS step counts (e.g. 0 5 10 20 40)")
    sg.add_argument("--groups", nargs="+", default=["erd", "dev", "heldout"])
    sg.add_argument("--targets", type=int, default=32)
    sg.add_argument("--heldout-targets", type=int, default=8)
    sg.add_argument("--per-class", type=int, default=50)
    c = sub.add_parser("capacity", help="one real arm trained alone from the shipped weights")
    c.add_argument("--robot", default="panda")
    c.add_argument("--minutes", type=float, default=10.0, help="training time (the monitor's time excluded)")
    c.add_argument("--max-steps", type=int, default=None, help="stop here too (equal-step comparisons)")
    c.add_argument("--lambda-anchor", type=float, default=0.0, help="0: the pure FK loss; 4: Solver.finetune()'s")
    c.add_argument("--w-pos", type=float, default=5.0)
    c.add_argument("--w-ori", type=float, default=1.0)
    c.add_argument("--eval-every", type=float, default=60.0, help="seconds of training between monitor runs")
    c.add_argument("--tag", default=None, help="JSON name suffix")
    f = sub.add_parser("finetune-weights", help="Solver.finetune()'s anchor weights: raw error and diversity")
    f.add_argument("--robots", default="kuka_kr6r900sixx,trossen_vx300s,ur5,kinova_jaco2_j2s6s200,panda,tiago_arm",
                   help="catalogue names, comma-separated")
    f.add_argument("--variants", nargs="+", default=["lambda_anchor=4", "lambda_anchor=1", "lambda_anchor=2,w_ori=2",
                                                     "lambda_anchor=1,w_ori=2"],
                   help="AnchorConfig fields per variant, e.g. lambda_anchor=1,w_ori=2 (an empty one: the defaults)")
    f.add_argument("--targets", type=int, default=64, help="raw best-of-16 targets per arm (as check.py finetune)")
    f.add_argument("--distinct-targets", type=int, default=10, help="sample(n=128) targets per arm")
    z = sub.add_parser("zero-configuration", help="raw error against the zero configuration's tip-to-axis distance")
    z.add_argument("--per-class", type=int, default=300, help="held-out robots per DoF class (6 and 7 DoF)")
    z.add_argument("--targets", type=int, default=8, help="targets per generated robot")
    z.add_argument("--robots", default="kinova_jaco2_j2s6s200,simple_humanoid_left_arm,panda,ur5",
                   help="catalogue names, comma-separated")
    z.add_argument("--arm-targets", type=int, default=32, help="targets per catalogue arm")
    st = sub.add_parser("straight", help="priors on straight generated robots and on arms near their first axis")
    st.add_argument("checkpoints", nargs="*", help="exports to compare on the same robots and targets (none: shipped)")
    st.add_argument("--per-class", type=int, default=50, help="straight held-out robots per DoF class (6-9 DoF)")
    st.add_argument("--targets", type=int, default=8, help="targets per generated robot")
    st.add_argument("--robots", default="", help="catalogue names, comma-separated (default: the distinct "
                                                 "example-robot-data arms)")
    st.add_argument("--arm-targets", type=int, default=32, help="targets per catalogue arm")
    return ap


def run(a) -> int:
    """Run the subcommand (one thread for torch and the C++ core)."""
    from .._threads import set_threads

    set_threads(1)
    data = {"metric": cmd_metric, "evaluate": cmd_evaluate, "wrist": cmd_wrist, "ratio": cmd_ratio, "signal": cmd_signal, "capacity": cmd_capacity,
            "rule-weight": cmd_rule_weight, "finetune-weights": cmd_finetune_weights,
            "zero-configuration": cmd_zero_configuration, "straight": cmd_straight}[a.cmd](a)
    _write(a.out, a.cmd + (f"-{a.tag}" if getattr(a, "tag", None) else ""), {"args": {k: v for k, v in vars(a).items()}, **data})
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik orientation-diagnosis") -> int:
    return main_of(build_parser, run, argv, prog)
