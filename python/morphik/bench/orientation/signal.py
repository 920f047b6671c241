"""Part 3 of the orientation diagnosis: how the training signal splits between position and orientation.

- `gradient_split`: at a student's weights, on batches of the training distribution (the zoo's train split, online,
  as `morphik.learn.distill` draws them), the norm of the gradient w.r.t. the network's parameters of each term of the
  distillation loss (`distill.distillation_loss`: the MSE to the teacher's endpoints, the FK position and
  orientation terms on every draw, and the winner-takes-all position and orientation terms on each target's best
  draw), with the recipe's weights and per unit weight, their cosines, and the orientation error of the
  regression targets themselves (the teacher's endpoints, before and after the recipe's DLS polish).
- `draw_spread`: the orientation error of each of a target's 16 draws, not only the selected one: its spread over
  draws, the share of its variance that lies between targets, and whether the draws are off by one common rotation.
"""
from __future__ import annotations

import numpy as np
import torch

from ...learn import kinematics
from .common import RobotGroup, prior_draws

__all__ = ["gradient_split", "draw_spread"]

TERMS = ("mse", "fk_pos", "fk_ori", "wta_pos", "wta_ori")


def _student(path: str):
    from ...learn.checkpoint import load_state
    from ...learn.onestep import OneStepConfig, OneStepIK

    ck = load_state(path)
    cfg = {k: v for k, v in ck["model_config"].items() if k in OneStepConfig.__dataclass_fields__}
    net = OneStepIK(OneStepConfig(**cfg))
    net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["ema"].items()})
    return net.train(), ck.get("train_config") or {}, ck.get("progress") or {}


def _flat_grad(loss: torch.Tensor, params: list) -> torch.Tensor:
    g = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return torch.cat([(x if x is not None else torch.zeros_like(p)).reshape(-1) for x, p in zip(g, params)])


def gradient_split(student_path: str, batches: int = 8, targets: int = 256, seed: int = 0, pool=None) -> dict:
    """Gradient norms of the distillation loss's terms at the weights of `student_path` (its own recipe, fp32);
    means over `batches` batches of `targets` x the recipe's draws."""
    from ...learn.distill import DistillConfig, _load_teacher, fk_losses, polish_targets, teacher_map
    from ...learn.training import OnlineData

    net, tc, prog = _student(student_path)
    cfg = DistillConfig.from_dict(tc)
    teacher, _ = _load_teacher(cfg.teacher)
    if pool is None:
        from ...robots.zoo import load_zoo
        pool = load_zoo(split="train")
    data = OnlineData(pool, collision_filter=cfg.collision_filter)
    gen = torch.Generator().manual_seed(seed)
    params = [p for p in net.parameters() if p.requires_grad]
    norms = {k: [] for k in TERMS}
    unit = {k: [] for k in TERMS}
    cos = {k: [] for k in ("mse.fk_ori", "mse.fk_pos", "fk_pos.fk_ori", "mse.ori_all", "pos_all.ori_all")}
    tgt_ori = {"teacher": [], "polished": [], "student": []}
    weights = {"mse": cfg.lambda_d, "fk_pos": cfg.lambda_fk * cfg.w_pos, "fk_ori": cfg.lambda_fk * cfg.w_ori,
               "wta_pos": cfg.lambda_wta * cfg.w_pos, "wta_ori": cfg.lambda_wta * cfg.w_ori}
    for _ in range(batches):
        ch, T, _theta = data.batch(targets, gen)
        B, n = T.shape[0], ch.w.shape[1]
        z = torch.randn(B, cfg.draws, n, generator=gen) * ch.mask[:, None, :].float()
        x_t = teacher_map(teacher, ch, T, z, cfg.teacher_steps)
        x_p = polish_targets(ch, T, x_t, cfg.teacher_polish) if cfg.teacher_polish > 0 else x_t
        x_s = net(ch, T, z).float()
        mask, dof = ch.mask[:, None, :].float(), ch.dof.float()[:, None]
        mse = ((((x_s - x_p) ** 2) * mask).sum(-1) / dof).mean()
        pos, ori = fk_losses(ch, x_s, T, cfg.beta)
        best = (cfg.w_pos * pos + cfg.w_ori * ori).view(B, cfg.draws).argmin(1).detach()
        r = torch.arange(B)
        raw = {"mse": mse, "fk_pos": pos.mean(), "fk_ori": ori.mean(),
               "wta_pos": pos.view(B, -1)[r, best].mean(), "wta_ori": ori.view(B, -1)[r, best].mean()}
        g = {k: _flat_grad(v, params) for k, v in raw.items()}
        for k in TERMS:
            unit[k].append(float(g[k].norm()))
            norms[k].append(float(g[k].norm()) * weights[k])
        gw = {k: g[k] * weights[k] for k in TERMS}
        pos_all, ori_all = gw["fk_pos"] + gw["wta_pos"], gw["fk_ori"] + gw["wta_ori"]

        def c(a, b):
            return float(torch.nn.functional.cosine_similarity(a, b, dim=0))
        cos["mse.fk_ori"].append(c(gw["mse"], gw["fk_ori"]))
        cos["mse.fk_pos"].append(c(gw["mse"], gw["fk_pos"]))
        cos["fk_pos.fk_ori"].append(c(gw["fk_pos"], gw["fk_ori"]))
        cos["mse.ori_all"].append(c(gw["mse"], ori_all))
        cos["pos_all.ori_all"].append(c(pos_all, ori_all))
        with torch.no_grad():
            rows = torch.arange(B).repeat_interleave(cfg.draws)
            c_ = ch.index(rows)
            for key, x in (("teacher", x_t), ("polished", x_p), ("student", x_s)):
                Th = kinematics.fk(c_.w, c_.p, c_.M, c_.to_theta(x.reshape(B * cfg.draws, n)))
                tgt_ori[key].append(np.degrees(kinematics.pose_error(Th, T[rows])[1].numpy()))
    ori_deg = {k: np.concatenate(v) for k, v in tgt_ori.items()}
    return {"checkpoint": student_path, "samples": int(prog.get("samples", 0)), "step": int(prog.get("step", 0)),
            "weights": weights, "grad_norm_weighted": {k: float(np.mean(v)) for k, v in norms.items()},
            "grad_norm_unit": {k: float(np.mean(v)) for k, v in unit.items()},
            "cosine": {k: float(np.mean(v)) for k, v in cos.items()},
            "target_ori_deg": {k: {"mean": float(v.mean()), "median": float(np.median(v)),
                                   "under_5deg": float(np.mean(v < 5))} for k, v in ori_deg.items()}}


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors `(..., 3)` of rotations `(..., 3, 3)` (angle up to pi)."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    ang = np.arccos(cos)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(ang)
    f = np.where(s > 1e-9, ang / np.maximum(2 * s, 1e-12), 0.5)
    return v * f[..., None]


def draw_spread(net, group: RobotGroup, per_robot: int, seed: int = 0) -> dict:
    """The 16 draws (of the prior `net`; None: uniform in the limits, for reference) of each target: orientation error per draw (min / median / max over draws, means over targets),
    the share of the orientation error's variance between targets, the common-rotation ratio
    |mean_k e_k| / mean_k |e_k| of the draws' error rotation vectors e_k = log(R_target^T R_k) (1: all off by one
    rotation; about 0.26 for 16 uncorrelated errors), the mean angle between two draws' tool orientations, and the
    mean within-target rank correlation of position and orientation error over draws."""
    from ...robot.chain import N_MAX
    from .common import uniform_draws

    rng = np.random.default_rng(seed)
    d = prior_draws(net, group, per_robot, rng) if net is not None else uniform_draws(group, per_robot, rng)
    N, S = d.ep.shape
    deg = np.degrees(d.eo)
    rows = np.repeat(d.idx, S)
    C = group.chains.subset(rows)
    import morphik._core as _core

    Tq = _core.fk_packed(C.w, C.p, C.M, C.dof, np.ascontiguousarray(d.theta.reshape(-1, N_MAX))).reshape(N, S, 4, 4)
    R, Rt = Tq[..., :3, :3], d.T[:, None, :3, :3]
    E = np.einsum("nsji,nsjk->nsik", np.broadcast_to(Rt, R.shape), R)          # R_target^T R_k
    e = _log_so3(E)
    common = np.linalg.norm(e.mean(1), axis=1) / np.maximum(np.linalg.norm(e, axis=2).mean(1), 1e-12)
    Rp = np.einsum("nsji,ntjk->nstik", R, R)                                  # R_s^T R_t
    pair = np.degrees(np.arccos(np.clip((np.trace(Rp, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    iu = np.triu_indices(S, 1)
    pair_mean = pair[:, iu[0], iu[1]].mean(1)
    total = deg.var()
    between = deg.mean(1).var()

    def ranks(x):
        return np.argsort(np.argsort(x, axis=1), axis=1).astype(float)
    rp, ro = ranks(d.ep), ranks(d.eo)
    rp -= rp.mean(1, keepdims=True)
    ro -= ro.mean(1, keepdims=True)
    rho = (rp * ro).sum(1) / np.sqrt((rp ** 2).sum(1) * (ro ** 2).sum(1))
    srt = np.sort(deg, axis=1)
    return {"group": group.name, "source": "prior" if net is not None else "uniform", "targets": int(N),
            "ori_min": float(srt[:, 0].mean()), "ori_q25": float(srt[:, S // 4].mean()),
            "ori_median": float(np.median(deg, axis=1).mean()), "ori_max": float(srt[:, -1].mean()),
            "ori_std_within": float(deg.std(1).mean()), "between_share": float(between / max(total, 1e-12)),
            "all_over_20": float(np.mean(srt[:, 0] > 20)), "common_ratio": float(common.mean()),
            "pairwise_deg": float(pair_mean.mean()), "rank_corr_pos_ori": float(np.nanmean(rho))}


def target_quality(polish_steps=(0, 5, 10, 20, 40), batches: int = 2, targets: int = 256, seed: int = 0,
                   teacher_path: str = "models/morphik-cpu-xs.pt", teacher_steps: int = 4, pool=None) -> list[dict]:
    """The distillation's regression targets (the teacher's `teacher_steps`-step endpoints, 4 draws per target of
    the training distribution) after each number of DLS polish steps (`distill.polish_targets`): their position
    [% of reach] and orientation [deg] errors per draw, the share within 1 mm-of-a-1-m-arm and 1 deg, how far the
    polish moved them (RMS over joints, normalised units), and the polish's time per 1024 draws."""
    from ...learn.distill import _load_teacher, polish_targets, teacher_map
    from ...learn.training import OnlineData

    teacher, _ = _load_teacher(teacher_path)
    if pool is None:
        from ...robots.zoo import load_zoo
        pool = load_zoo(split="train")
    data = OnlineData(pool)
    gen = torch.Generator().manual_seed(seed)
    acc = {s: {"pos": [], "ori": [], "move": [], "sec": 0.0} for s in polish_steps}
    import time

    for _ in range(batches):
        ch, T, _theta = data.batch(targets, gen)
        B, n = T.shape[0], ch.w.shape[1]
        z = torch.randn(B, 4, n, generator=gen) * ch.mask[:, None, :].float()
        x_t = teacher_map(teacher, ch, T, z, teacher_steps)
        rows = torch.arange(B).repeat_interleave(4)
        c_ = ch.index(rows)
        dof = ch.dof.float()[:, None]
        for s in polish_steps:
            t0 = time.perf_counter()
            x = polish_targets(ch, T, x_t, s) if s > 0 else x_t
            acc[s]["sec"] += time.perf_counter() - t0
            Th = kinematics.fk(c_.w, c_.p, c_.M, c_.to_theta(x.reshape(B * 4, n)))
            ep, eo = kinematics.pose_error(Th, T[rows])
            acc[s]["pos"].append(ep.numpy() * 100)
            acc[s]["ori"].append(np.degrees(eo.numpy()))
            acc[s]["move"].append(torch.sqrt((((x - x_t) ** 2) * ch.mask[:, None, :]).sum(-1) / dof).reshape(-1).numpy())
    out = []
    for s, v in acc.items():
        p, o, m = (np.concatenate(v[k]) for k in ("pos", "ori", "move"))
        out.append({"polish_steps": s, "pos_mean": float(p.mean()), "pos_median": float(np.median(p)),
                    "ori_mean": float(o.mean()), "ori_median": float(np.median(o)),
                    "in_spec": float(np.mean((p < 0.1) & (o < 1.0))), "ori_under_5": float(np.mean(o < 5)),
                    "move_rms_x": float(m.mean()), "ms_per_1024": 1e3 * v["sec"] / (batches * targets * 4 / 1024)})
    return out
