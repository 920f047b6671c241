"""The paper's evaluation, batched over robots: Table III (best of 16, raw and after DLS), Table II (null space
spread), Table V (timing) and Figure 5 (per-robot bars).

Everything runs on canonical chains (reach 1), so position errors are fractions of the reach; robots of every
DoF are packed together and go through `morphik._core.fk_packed` / `dls_packed` in one call per chunk:
nothing in Python per target.

Protocol (the paper's):
- targets are FK of configurations uniform within the limits;
- "best of 16": 16 model samples per target, the one with the lowest raw score `pos_err/reach + rot_err [rad]`
  is kept, then polished by the DLS (`SolverOptions.damping`, adaptive) and reported after 0, 1, 3, 5 steps;
- "random init": 16 configurations uniform within the limits, the same selection and the same DLS;
- Table II: 128 samples per pose, 3 DLS steps each; in spec = within 1% of reach and 2 degrees; distinct_0.25
  = greedy count of in-spec samples differing by >= 0.25 rad in some joint from every kept one; std = the
  standard deviation over in-spec samples per joint, averaged over the joints, then over poses.
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np
import torch

from . import _core
from .chain import N_MAX, PackedChains, pack, pose_error
from .errors import CheckpointError

__all__ = [
    "RobotSet", "heldout_set", "real_set", "load_model", "random_targets", "model_seeds", "uniform_seeds",
    "packed_errors", "best_of", "dls_curve", "summarize", "distinct_counts", "table3", "table2", "timing",
    "PAPER_TABLES", "paper_tables", "markdown_table", "figure5", "threads",
]

DOFS = (6, 7, 8, 9)
DLS_COLUMNS = (0, 1, 3, 5)
SPEC_POSITION = 0.01
"""Table II's spec: 1% of reach ..."""
SPEC_ORIENTATION = float(np.radians(2.0))
"""... and 2 degrees."""
DISTINCT_THRESHOLD = 0.25


def paper_tables_path() -> Optional[Path]:
    """Where the paper's tables are read from (None: nowhere)."""
    env = os.environ.get("MORPHIK_PAPER_TABLES")
    cands = [Path(env)] if env else []
    here = Path(__file__).resolve()
    cands.append(here.parent / "paper_tables.json")  # a copy of the paper's tables, shipped with the package
    cands += [p / "shared" / "paper" / "tables.json" for p in here.parents]
    return next((c for c in cands if c.is_file()), None)


def paper_tables() -> dict:
    """The paper's numbers ($MORPHIK_PAPER_TABLES, else the packaged copy `morphik/paper_tables.json`)."""
    p = paper_tables_path()
    return json.loads(p.read_text()) if p else {}


PAPER_TABLES = paper_tables()


# robot sets ---------------------------------------------------------------------------------------
@dataclass
class RobotSet:
    """Canonical chains of one robot group, packed, with a name per robot."""

    group: str  # "Heldout" or "Real"
    chains: PackedChains
    names: list

    def __len__(self) -> int:
        return len(self.chains)

    @property
    def dof(self) -> np.ndarray:
        return self.chains.dof

    def subset(self, index: np.ndarray) -> "RobotSet":
        index = np.asarray(index)
        return RobotSet(self.group, self.chains.subset(index), [self.names[i] for i in index])

    def per_class(self, count: Optional[int]) -> "RobotSet":
        """The first `count` robots of each DoF class (all with None)."""
        if count is None:
            return self
        keep = np.concatenate([np.flatnonzero(self.dof == d)[:count] for d in DOFS])
        return self.subset(np.sort(keep))


def heldout_set(per_class: int = 200, dofs: Sequence[int] = DOFS, seed: int = 0) -> RobotSet:
    """The held-out synthetic robots: indices 0..per_class-1 of each DoF class (the zoo's held-out split,
    generated directly: robot (dof, index) does not depend on the zoo's size)."""
    from . import zoo

    if per_class > zoo.HELDOUT_PER_CLASS:
        raise ValueError(f"at most {zoo.HELDOUT_PER_CLASS} held-out robots per class")
    parts, names = [], []
    for d in dofs:
        parts.append(zoo.generate_packed(int(d), per_class, seed=seed, start=0))
        names += [f"zoo-{d}-{i}" for i in range(per_class)]
    return RobotSet("Heldout", PackedChains.concatenate(parts), names)


def real_set(dofs: Sequence[int] = DOFS, names: Optional[Sequence[str]] = None, progress: bool = False) -> RobotSet:
    """The real catalogue (`morphik.robots`), canonical chains packed."""
    from . import robots

    entries = [robots.get(n) for n in names] if names else robots.catalogue(dofs)
    it = entries
    if progress:
        from tqdm import tqdm

        it = tqdm(entries, desc="real robots", unit="robot", leave=False)
    chains = [e.chain().canonical().chain for e in it]
    return RobotSet("Real", pack(chains), [e.name for e in entries])


def load_model(path: Optional[str] = None, device: str = "cpu", quiet: bool = False):
    """`load_checkpoint(path)`; with no path and no shipped checkpoint, an untrained tiny model (with a warning).

    Returns (model, label)."""
    from .checkpoint import load_checkpoint
    from .model import ModelConfig, MorphIK

    def labelled(p):
        net = load_checkpoint(p, device=device)
        prog = (getattr(net, "metadata", None) or {}).get("progress") or {}
        extra = ", ".join(x for x in (f"step {prog['step']}" if "step" in prog else "",
                                      f"{prog['samples']:,} samples" if "samples" in prog else "",
                                      f"{prog['wall_s'] / 3600:.2f} h" if "wall_s" in prog else "") if x)
        return net, os.path.basename(str(p)) + (f" ({extra})" if extra else "")

    if path is not None:
        return labelled(path)
    try:
        from .checkpoint import default_checkpoint_path

        return labelled(default_checkpoint_path())
    except CheckpointError as e:
        if not quiet:
            warnings.warn(f"{e}; using an UNTRAINED tiny model (numbers are not the model's)", stacklevel=2)
        torch.manual_seed(0)
        return MorphIK(ModelConfig.tiny()).to(device).eval(), "untrained tiny model"


def display_command(script: str, argv: Sequence[str]) -> str:
    """The command line for a results file: absolute paths shortened to their file name (no machine paths)."""
    return " ".join(["python", script] + [os.path.basename(a) if os.path.isabs(a) else a for a in argv])


# targets, seeds, errors -----------------------------------------------------------------------------
def random_targets(chains: PackedChains, per_robot: int, rng: np.random.Generator):
    """`per_robot` reachable targets per robot: (robot index (N,), configurations (N,9), poses (N,4,4))."""
    idx = np.repeat(np.arange(len(chains)), per_robot)
    C = chains.subset(idx)
    q = rng.uniform(C.lower, C.upper)
    return idx, q, _core.fk_packed(C.w, C.p, C.M, C.dof, np.ascontiguousarray(q))


def model_seeds(net, chains: PackedChains, idx: np.ndarray, T: np.ndarray, n_samples: int = 16, steps: int = 10,
                chunk_samples: int = 2048, seed: int = 0, progress: Optional[str] = None) -> np.ndarray:
    """Model samples `(N, S, 9)` float64 for targets `T (N,4,4)` of robots `chains[idx]`, in chunks."""
    N = len(idx)
    out = np.zeros((N, n_samples, N_MAX))
    per = max(1, chunk_samples // n_samples)
    starts = range(0, N, per)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=progress, unit="chunk", leave=False)
    g = torch.Generator(device=next(net.parameters()).device)
    g.manual_seed(seed)
    with torch.inference_mode():
        for s in starts:
            sl = slice(s, min(N, s + per))
            th = net.sample(chains.subset(idx[sl]), T[sl], n_samples=n_samples, steps=steps, generator=g)
            out[sl] = th.double().cpu().numpy()
    return out


def uniform_seeds(chains: PackedChains, idx: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """`n_samples` configurations uniform within the limits per target: `(N, S, 9)` (padding 0)."""
    lo, hi = chains.lower[idx][:, None, :], chains.upper[idx][:, None, :]
    return lo + (hi - lo) * rng.random((len(idx), n_samples, N_MAX))


def packed_errors(chains: PackedChains, idx: np.ndarray, q: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (reach units) and orientation (rad) errors of `q (N,9)` or `(N,S,9)` against `T (N,4,4)`."""
    shape = q.shape[:-1]
    S = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    rows = np.repeat(idx, S)
    C = chains.subset(rows)
    Tq = _core.fk_packed(C.w, C.p, C.M, C.dof, np.ascontiguousarray(q.reshape(-1, N_MAX)))
    ep, eo = pose_error(Tq, np.repeat(T, S, axis=0))
    return ep.reshape(shape), eo.reshape(shape)


def raw_score(ep: np.ndarray, eo: np.ndarray, select: str = "pose") -> np.ndarray:
    """Selection score of the best-of-k rule: "pose" = position (reach units) + orientation (rad);
    "position" = position only (as ../shared/acceptance/check.py and the training monitor select)."""
    if select == "position":
        return ep
    if select != "pose":
        raise ValueError(f"select must be 'pose' or 'position', got {select!r}")
    return ep + eo


def best_of(chains: PackedChains, idx: np.ndarray, seeds: np.ndarray, T: np.ndarray, select: str = "pose") -> np.ndarray:
    """Per target the seed of lowest raw score: `(N,9)`."""
    ep, eo = packed_errors(chains, idx, seeds, T)
    pick = np.argmin(raw_score(ep, eo, select), axis=1)
    return seeds[np.arange(len(idx)), pick]


def dls_curve(chains: PackedChains, idx: np.ndarray, q: np.ndarray, T: np.ndarray, steps: int = 5,
              damping: Optional[float] = None, chunk: int = 65536):
    """DLS from `q (N,9)`: (q after `steps`, position error (N, steps+1), orientation error (N, steps+1));
    column k is the error after k steps."""
    if damping is None:
        from .solver import SolverOptions

        damping = SolverOptions().damping
    N = len(idx)
    qo, ep, eo = np.zeros_like(q), np.zeros((N, steps + 1)), np.zeros((N, steps + 1))
    for s in range(0, N, chunk):
        sl = slice(s, min(N, s + chunk))
        C = chains.subset(idx[sl])
        qo[sl], ep[sl], eo[sl] = _core.dls_packed(C.w, C.p, C.M, C.dof, C.lower, C.upper,
                                                  np.ascontiguousarray(q[sl]), np.ascontiguousarray(T[sl]),
                                                  int(steps), float(damping), 1.0, 1.0, True)
    return qo, ep, eo


def summarize(x: np.ndarray) -> dict:
    """mean, median, p99 of a sample."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return dict(mean=float("nan"), median=float("nan"), p99=float("nan"))
    return dict(mean=float(np.mean(x)), median=float(np.median(x)), p99=float(np.percentile(x, 99)))


# Table III -----------------------------------------------------------------------------------------
@dataclass
class Table3Result:
    """Per target errors for one robot set: `pos_pct (N, len(columns))`, `ori_deg (N, len(columns))`, for the
    model and the random-init baseline, with the robot index of every target."""

    robots: RobotSet
    idx: np.ndarray
    columns: tuple
    pos_pct: np.ndarray
    ori_deg: np.ndarray
    rand_pos_pct: np.ndarray
    rand_ori_deg: np.ndarray

    def groups(self) -> list[tuple[str, np.ndarray, int]]:
        """(label, target mask, robot count) per DoF class present, then all."""
        out = []
        dof = self.robots.dof[self.idx]
        for d in DOFS:
            m = dof == d
            if m.any():
                out.append((f"{self.robots.group} {d}-DoF", m, int(np.sum(self.robots.dof == d))))
        out.append((f"{self.robots.group}, all", np.ones(len(self.idx), bool), len(self.robots)))
        return out

    def ratio(self, column: int) -> float:
        """random-init mean position error / ours, at DLS column `column` (0 = raw)."""
        k = self.columns.index(column)
        return float(np.mean(self.rand_pos_pct[:, k]) / max(np.mean(self.pos_pct[:, k]), 1e-300))

    def per_robot_means(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, columns) mean position % and orientation degrees per robot."""
        R = len(self.robots)
        cnt = np.bincount(self.idx, minlength=R)[:, None]
        P = np.stack([np.bincount(self.idx, self.pos_pct[:, k], minlength=R) for k in range(len(self.columns))], 1)
        O = np.stack([np.bincount(self.idx, self.ori_deg[:, k], minlength=R) for k in range(len(self.columns))], 1)
        return P / np.maximum(cnt, 1), O / np.maximum(cnt, 1)


def table3(net, robots: RobotSet, per_robot: int, rng: np.random.Generator, columns: Sequence[int] = DLS_COLUMNS,
           n_samples: int = 16, flow_steps: int = 10, damping: Optional[float] = None,
           progress: bool = True, select: str = "pose") -> Table3Result:
    """Best-of-`n_samples` model seeds and random seeds on `per_robot` random reachable targets per robot,
    errors after each number of DLS steps in `columns`."""
    idx, _, T = random_targets(robots.chains, per_robot, rng)
    steps = max(columns)
    seeds = model_seeds(net, robots.chains, idx, T, n_samples, flow_steps, seed=int(rng.integers(2**31)),
                        progress=f"{robots.group}: model" if progress else None)
    best = best_of(robots.chains, idx, seeds, T, select)
    rbest = best_of(robots.chains, idx, uniform_seeds(robots.chains, idx, n_samples, rng), T, select)
    cols = list(columns)

    def curve(q):
        if steps == 0:
            ep, eo = packed_errors(robots.chains, idx, q, T)
            return ep[:, None] * 100, np.degrees(eo)[:, None]
        _, ep, eo = dls_curve(robots.chains, idx, q, T, steps, damping)
        return ep[:, cols] * 100, np.degrees(eo[:, cols])

    p, o = curve(best)
    rp, ro = curve(rbest)
    return Table3Result(robots, idx, tuple(cols), p, o, rp, ro)


def _paper_t3(label: str) -> Optional[dict]:
    return PAPER_TABLES.get("table3_performance_best_of_16", {}).get(label)


def _cell(ours: float, paper: Optional[float], fmt: str) -> str:
    s = format(ours, fmt)
    return s + (f" ({format(paper, fmt)})" if paper is not None else "")


def table3_markdown(results: Sequence[Table3Result], raw_only: bool = False) -> str:
    """Table III as markdown, ours with the paper's number in parentheses."""
    names = {0: "raw", 1: "+1 DLS", 3: "+3 DLS", 5: "+5 DLS"}
    keys = {0: "raw", 1: "dls1", 3: "dls3", 5: "dls5"}
    cols = [c for c in results[0].columns if not raw_only or c == 0]
    head = ["group (robots)", "stat"]
    for c in cols:
        head += [f"{names[c]} pos %", f"{names[c]} ori °"]
    rows = []
    for r in results:
        blocks = [(lab, m, n, r.pos_pct, r.ori_deg, lab) for lab, m, n in r.groups()]
        allm = np.ones(len(r.idx), bool)
        lab = f"{r.robots.group}, all (random init)"
        blocks.append((lab, allm, len(r.robots), r.rand_pos_pct, r.rand_ori_deg,
                       "Heldout, all (random init)" if r.robots.group == "Heldout" else "Real, all (random init)"))
        for label, m, n, P, O, pkey in blocks:
            paper = _paper_t3(pkey.replace("Heldout ", "Heldout ").replace("Real ", "Real "))
            for stat in ("mean", "median", "p99"):
                row = [f"{label} ({n})" if stat == "mean" else "", stat]
                for c in cols:
                    k = r.columns.index(c)
                    pp = paper[stat].get(f"{keys[c]}_pos_pct") if paper else None
                    po = paper[stat].get(f"{keys[c]}_ori_deg") if paper else None
                    row += [_cell(summarize(P[m, k])[stat], pp, ".3f"), _cell(summarize(O[m, k])[stat], po, ".2f")]
                rows.append(row)
    return markdown_table(head, rows)


def acceptance_lines(results: Sequence[Table3Result]) -> list[str]:
    """The acceptance figure: random-init+3 DLS mean / ours+3 DLS mean (bar >= 3x), and the raw ratio."""
    out = []
    for r in results:
        raw = r.ratio(0)
        s = f"{r.robots.group}: raw ratio {raw:.2f}x (random {np.mean(r.rand_pos_pct[:, 0]):.3f}% / ours {np.mean(r.pos_pct[:, 0]):.3f}%)"
        if 3 in r.columns:
            k = r.columns.index(3)
            d3 = r.ratio(3)
            s += (f"; +3 DLS ratio {d3:.2f}x (random {np.mean(r.rand_pos_pct[:, k]):.4f}% / ours "
                  f"{np.mean(r.pos_pct[:, k]):.4f}%) -> {'PASS' if d3 >= 3 else 'FAIL'} (bar 3x)")
        out.append(s)
    return out


def markdown_table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(map(str, head)) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


# Table II ------------------------------------------------------------------------------------------
def distinct_counts(angles: np.ndarray, ok: np.ndarray, threshold: float = DISTINCT_THRESHOLD) -> np.ndarray:
    """Greedy distinct count per pose, vectorised over poses: `angles (P,S,n)`, `ok (P,S)` -> `(P,)`.

    Same rule as `SampleSet.distinct`: in index order, an in-spec sample is kept when it differs from every kept
    one by >= threshold in some joint."""
    P, S = ok.shape
    kept = np.zeros((P, S), dtype=bool)
    for i in range(S):
        d = np.abs(angles - angles[:, i:i + 1]).max(axis=2)  # (P,S)
        conflict = (kept & (d < threshold)).any(axis=1)
        kept[:, i] = ok[:, i] & ~conflict
    return kept.sum(axis=1)


@dataclass
class Table2Result:
    robots: RobotSet
    pose_robot: np.ndarray  # (P,) robot of each pose
    in_spec: np.ndarray  # (P,) count of 128
    distinct: np.ndarray  # (P,)
    std: np.ndarray  # (P,) nan with < 2 in-spec samples
    samples: int


def table2(net, robots: RobotSet, poses: int, rng: np.random.Generator, samples: int = 128, dls_steps: int = 3,
           flow_steps: int = 10, damping: Optional[float] = None, chunk_poses: int = 64,
           progress: bool = True) -> Table2Result:
    """`poses` random poses per robot, `samples` model samples each, `dls_steps` DLS steps: in spec, distinct, std."""
    idx, _, T = random_targets(robots.chains, poses, rng)
    N = len(idx)
    ins, dist, std = np.zeros(N, np.int64), np.zeros(N, np.int64), np.full(N, np.nan)
    starts = range(0, N, chunk_poses)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=f"{robots.group}: null space", unit="chunk", leave=False)
    for s in starts:
        sl = slice(s, min(N, s + chunk_poses))
        ii, TT = idx[sl], T[sl]
        seeds = model_seeds(net, robots.chains, ii, TT, samples, flow_steps, seed=int(rng.integers(2**31)))
        rows = np.repeat(ii, samples)
        q, ep, eo = dls_curve(robots.chains, rows, seeds.reshape(-1, N_MAX), np.repeat(TT, samples, axis=0),
                              dls_steps, damping)
        ok = ((ep[:, -1] < SPEC_POSITION) & (eo[:, -1] < SPEC_ORIENTATION)).reshape(-1, samples)
        q = q.reshape(-1, samples, N_MAX)
        ins[sl] = ok.sum(1)
        dist[sl] = distinct_counts(q, ok)
        cnt = ok.sum(1)
        dof = robots.dof[ii]
        mean = (q * ok[..., None]).sum(1) / np.maximum(cnt, 1)[:, None]
        var = (((q - mean[:, None, :]) ** 2) * ok[..., None]).sum(1) / np.maximum(cnt - 1, 1)[:, None]
        jstd = np.sqrt(var)
        active = np.arange(N_MAX)[None, :] < dof[:, None]
        s_pose = (jstd * active).sum(1) / dof
        std[sl] = np.where(cnt >= 2, s_pose, np.nan)
    return Table2Result(robots, idx, ins, dist, std, samples)


def table2_markdown(results: Sequence[Table2Result]) -> str:
    paper = PAPER_TABLES.get("table2_nullspace_128_samples_3_dls", {})
    head = ["group (robots × poses)", f"in spec / {results[0].samples}", "distinct_0.25", "std [rad]"]
    rows = []
    for r in results:
        dof = r.robots.dof[r.pose_robot]
        groups = [(d, dof == d) for d in DOFS if (dof == d).any()] + [(None, np.ones(len(dof), bool))]
        for d, m in groups:
            key = f"{r.robots.group.lower()}_{d}dof" if d else None
            p = paper.get(key, {}) if key else {}
            n_rob = int(np.sum(r.robots.dof == d)) if d else len(r.robots)
            label = f"{r.robots.group} {d}-DoF" if d else f"{r.robots.group}, all"
            rows.append([f"{label} ({n_rob} × {int(m.sum() // max(n_rob, 1))})",
                         _cell(float(np.mean(r.in_spec[m])), p.get("in_spec_of_128"), ".1f"),
                         _cell(float(np.mean(r.distinct[m])), p.get("distinct_0_25"), ".1f"),
                         _cell(float(np.nanmean(r.std[m])) if np.isfinite(r.std[m]).any() else float("nan"),
                               p.get("std_rad"), ".2f")])
    return markdown_table(head, rows)


# Table V -------------------------------------------------------------------------------------------
def timing(solver, batches: Sequence[int] = (1, 8, 64, 512), samples: int = 16, polish_steps: int = 3,
           repeats: Optional[Callable[[int], int]] = None, rng: Optional[np.random.Generator] = None,
           single_thread_below: int = 64) -> list[dict]:
    """Median wall times [ms] of the stages of `Solver.solve` per batch of poses (refinement off, as in the
    paper's pipeline: model -> DLS -> select): model, +DLS, select (the rest of `solve`), total (`solve()`).
    Batches below `single_thread_below` poses run on one thread (torch and C++)."""
    import copy
    import dataclasses

    rng = rng or np.random.default_rng(0)
    s = copy.copy(solver)
    s.options = dataclasses.replace(solver.options, refine_steps=0)
    chain = solver.chain
    repeats = repeats or (lambda b: max(3, min(30, 512 // b)))
    rows = []
    for B in batches:
        T = chain.fk(chain.random_q(B, rng))
        Tc = s.canonical.to_canonical_pose(T)
        Tk = np.repeat(Tc, samples, axis=0)
        with threads(1 if B < single_thread_below else 0):
            rows.append(_time_batch(s, B, T, Tc, Tk, samples, polish_steps, repeats(B)))
    return rows


def _time_batch(s, B, T, Tc, Tk, samples, polish_steps, n_rep) -> dict:
    """model = `_seeds`; dls = `_polish_canonical`; select = `solve()` with those two stages replaced by their
    cached outputs (pose mapping, scoring, argmin, Pinocchio q); total = the real `solve()`."""
    import copy

    s.solve(T, samples=samples, polish_steps=polish_steps)  # warm-up
    tm, td, ts, tt = [], [], [], []
    for _ in range(n_rep):
        with torch.inference_mode():
            t0 = time.perf_counter()
            th = s._seeds(Tc, samples)
            t1 = time.perf_counter()
            pol = s._polish_canonical(th.reshape(B * samples, -1), Tk, polish_steps)
            t2 = time.perf_counter()
            cached = copy.copy(s)  # selection alone: cached seeds and polish, no refinement or final steps
            cached.options = replace(s.options, refine_steps=0, restarts=0, final_steps=0)
            cached._seeds = lambda Tc_, k, th=th: th
            cached._polish_canonical = lambda *a, pol=pol: tuple(x.copy() for x in pol)
            t3 = time.perf_counter()
            cached.solve(T, samples=samples, polish_steps=polish_steps)
            t4 = time.perf_counter()
            s.solve(T, samples=samples, polish_steps=polish_steps)
            t5 = time.perf_counter()
        tm.append(t1 - t0), td.append(t2 - t1), ts.append(t4 - t3), tt.append(t5 - t4)
    m, d, sel, t = (1e3 * float(np.median(x)) for x in (tm, td, ts, tt))
    return dict(poses=B, model_ms=m, model_per_pose_ms=m / B, dls_ms=d, select_ms=sel, total_ms=t, total_per_pose_ms=t / B)


def timing_markdown(rows: Sequence[dict], device: str) -> str:
    paper = {r["poses"]: r for r in PAPER_TABLES.get("table5_timing_rtx5080", [])}
    head = ["poses", "model ms", "model ms / pose", "+3 DLS ms", "select ms", "total ms", "total ms / pose"]
    out = []
    for r in rows:
        p = paper.get(r["poses"], {})
        out.append([r["poses"], _cell(r["model_ms"], p.get("model_ms"), ".2f"),
                    _cell(r["model_per_pose_ms"], p.get("model_per_pose_ms"), ".3f"),
                    _cell(r["dls_ms"], p.get("dls3_ms"), ".2f"), _cell(r["select_ms"], p.get("select_ms"), ".2f"),
                    _cell(r["total_ms"], p.get("total_ms"), ".2f"),
                    _cell(r["total_per_pose_ms"], p.get("total_per_pose_ms"), ".3f")])
    return f"Ours on {device} (paper on one RTX 5080 in parentheses)\n\n" + markdown_table(head, out)


class threads:
    """Torch and C++ thread count inside a block (batch-1 calls run on one thread: no pool spin-up, and on a
    busy machine no waiting for a second core)."""

    def __init__(self, n):
        self.n = n

    def __enter__(self):
        from morphik import _core

        self.old = (torch.get_num_threads(), _core.get_num_threads())
        if self.n:
            torch.set_num_threads(self.n)
            _core.set_num_threads(self.n)

    def __exit__(self, *exc):
        from morphik import _core

        torch.set_num_threads(self.old[0])
        _core.set_num_threads(self.old[1])


# Figure 5 ------------------------------------------------------------------------------------------
def figure5(result: Table3Result, path: str, title: str = "") -> str:
    """Per-robot bar chart of mean position error (% of reach) and orientation error (°): raw, +1, +3 DLS."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    P, O = result.per_robot_means()
    cols = [c for c in (0, 1, 3) if c in result.columns]
    labels = {0: "raw", 1: "+1 DLS", 3: "+3 DLS"}
    R = len(result.robots)
    x = np.arange(R)
    w = 0.8 / len(cols)
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.22 * R + 2), 7), sharex=True)
    for j, c in enumerate(cols):
        k = result.columns.index(c)
        axes[0].bar(x + (j - (len(cols) - 1) / 2) * w, P[:, k], w, label=labels[c])
        axes[1].bar(x + (j - (len(cols) - 1) / 2) * w, O[:, k], w, label=labels[c])
    axes[0].set_ylabel("position error [% of reach]")
    axes[1].set_ylabel("orientation error [°]")
    for ax in axes:
        ax.grid(axis="y", alpha=0.3)
        ax.set_yscale("log")
    axes[0].legend()
    axes[1].set_xticks(x)
    axes[1].set_xticklabels([f"{n} ({d})" for n, d in zip(result.robots.names, result.robots.dof)], rotation=90, fontsize=7)
    fig.suptitle(title or f"Mean error per real robot ({len(result.idx) // max(R, 1)} random poses each), best of 16")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
