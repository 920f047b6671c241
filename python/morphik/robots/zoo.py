"""The procedural robot zoo of the paper's "Dataset" section: random revolute chains, canonical and of unit length.

Recipe (every constant below is named after its rule):

- **Links.** A chain of n joints has n links: n-1 between consecutive axis points and the tool segment
  (last axis point to the tool point), i.e. the segments of the canonical path whose total is the reach.
  Each link is zero with probability `P_ZERO_LINK` (the adjacent axes then intersect: pseudo-spherical
  joints); the remaining arm links share the arm's length as a Dirichlet(`DIRICHLET_ALPHA`) draw.
- **Axes.** Joint i > 0 is parallel to joint i-1 (`P_PARALLEL`), orthogonal to it (`P_ORTHOGONAL`) or uniform
  on the sphere (`P_UNIFORM`), exactly (to ~1e-16). Two parallel axes joined by a zero link would be one and
  the same line (a joint that adds nothing), so a parallel relation only follows a non-zero link; the
  probabilities are conditioned on the link so that the marginals above hold exactly.
- **Wrist.** A `P_WRIST` share of the 7-, 8- and 9-DoF chains end in a compact two-joint wrist: the last two
  joints, each orthogonal to the one before (Shadow-Hand-like), with short links (`WRIST_LINK`, `WRIST_TOOL`,
  fractions of the reach) and limited ranges.
- **Limits.** Symmetric, half-range U`ARM_HALF_RANGE` for arm joints and U`WRIST_HALF_RANGE` for wrist joints.
- **Tool.** Orientation uniform on SO(3) (a normalised Gaussian quaternion).
- **Capsules.** Radius U`RADIUS_BASE` (fraction of the reach) at the base, tapering linearly to
  U`RADIUS_TIP_RATIO` of it at the tool.
- **Geometry.** Link i leaves axis point i perpendicular to axis i+1, so axis point i+1 is already the point
  of axis i+1 closest to axis point i and the canonical path keeps the sampled lengths exactly; the links up
  to the first axis that is not parallel to the first run along the common normal of the two (where the
  canonical form puts the first axis point). Each link keeps roughly the heading of the one before
  (`HEADING_NOISE`), which makes arm-like chains rather than balls of wool. Every robot is then put in
  canonical form by the C++ core (`morphik._core.canonicalize`): reach 1, first axis +z.
- **Straight robots (opt-in, `straight_share`).** The default geometry rarely puts the zero configuration's tip
  near the first axis, as Jaco's, iiwa's or Gen3's stretched-up zero does; the prior is worst on such arms
  (`results/orientation.md`, section 14). With `straight_share > 0` that share of robots puts the second axis
  through the first (a zero first link), makes each orthogonal axis a roll (along the first axis) or a pitch
  (across it), drops the links that would end at a roll axis along the first
  (`STRAIGHT_ROLL_COS`) and aims every other link along the first axis (either sign, `STRAIGHT_HEADING_NOISE`);
  everything else is drawn as above.
  The default (0) draws exactly the robots it always did: the choice uses the block's spare uniforms.

Robot (dof, index) depends only on (seed, dof, index), never on how many are generated or in what order:
its random numbers come from `numpy.random.default_rng([seed, dof, index])` as one fixed-size block.

The default zoo has `DEFAULT_PER_CLASS` robots per DoF class; indices `0 .. HELDOUT_PER_CLASS-1` of each class
are held out for evaluation and never appear in the training split. `load_zoo` caches each class as an
`.npz` under the user's cache directory, keyed by `GENERATOR_VERSION`, seed and size.
"""
from __future__ import annotations

import os
from typing import Iterable, Optional, Sequence

import numpy as np

import morphik._core as _core
from .._files import atomic_write, cache_dir
from ..robot.chain import MAX_DOF, MIN_DOF, N_MAX, Chain, PackedChains
from ..errors import InvalidArgument

__all__ = [
    "GENERATOR_VERSION", "DEFAULT_PER_CLASS", "HELDOUT_PER_CLASS", "DOFS",
    "generate", "generate_packed", "sample_raw", "load_zoo", "split_ids", "cache_dir",
]

GENERATOR_VERSION = 1
"""Bump whenever a rule or the random-number layout changes: it keys the cache."""
DOFS = (6, 7, 8, 9)
DEFAULT_PER_CLASS = 100_000
HELDOUT_PER_CLASS = 200

DIRICHLET_ALPHA = 2
"""Fixed: the Gamma(2) draws behind the Dirichlet are sums of two exponentials of the robot's uniforms."""
P_ZERO_LINK = 0.35
P_PARALLEL, P_ORTHOGONAL, P_UNIFORM = 0.25, 0.55, 0.20
P_WRIST = 0.30
WRIST_DOFS = (7, 8, 9)
ARM_HALF_RANGE = (0.9, np.pi)
WRIST_HALF_RANGE = (0.15, 0.9)
WRIST_LINK = (0.01, 0.05)
"""Length of the link between the two wrist axes, as a fraction of the reach (when not zero)."""
WRIST_TOOL = (0.03, 0.10)
"""Length of the wrist's tool segment, as a fraction of the reach (when not zero)."""
RADIUS_BASE = (0.03, 0.05)
RADIUS_TIP_RATIO = (0.6, 0.9)
HEADING_NOISE = 0.7
"""Std of the Gaussian added to the previous link's direction before projecting the next one."""
STRAIGHT_HEADING_NOISE = 0.05
"""Straight robots: std of the Gaussian added to the first axis's direction before projecting each link."""
STRAIGHT_ROLL_COS = 0.9
"""Straight robots: a link whose next axis is this close to the first axis's direction (|cos|) is dropped (a
roll joint on the arm's line, as in Jaco's or iiwa's forearm), its length shared out over the other arm links."""

PARALLEL, ORTHOGONAL, UNIFORM = 0, 1, 2

# Relation probabilities given the link before the joint: never parallel after a zero link.
_P_REL_AFTER_ZERO = np.array([0.0, P_ORTHOGONAL, P_UNIFORM]) / (P_ORTHOGONAL + P_UNIFORM)
_P_REL_AFTER_LINK = (np.array([P_PARALLEL, P_ORTHOGONAL, P_UNIFORM]) - P_ZERO_LINK * _P_REL_AFTER_ZERO) / (1 - P_ZERO_LINK)

# Layout of the per-robot random block (slots for N_MAX joints, whatever the DoF).
_U_WRIST, _U_REL, _U_ZERO, _U_GAMMA, _U_HALF, _U_PHI, _U_WLEN, _U_RAD, _U_STRAIGHT = 0, 1, 10, 19, 37, 46, 55, 57, 59
_N_UNIFORM = 64
_G_SPHERE, _G_HEADING, _G_QUAT = 0, 27, 57
_N_NORMAL = 64


def _random_blocks(dof: int, indices: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per robot one block of uniforms `(R, _N_UNIFORM)` and one of standard normals `(R, _N_NORMAL)`."""
    U = np.empty((len(indices), _N_UNIFORM))
    G = np.empty((len(indices), _N_NORMAL))
    for j, idx in enumerate(indices):
        rng = np.random.default_rng([int(seed), int(dof), int(idx)])
        U[j] = rng.random(_N_UNIFORM)
        G[j] = rng.standard_normal(_N_NORMAL)
    return U, G


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular_basis(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors `(R,3)` completing each unit `w (R,3)` to an orthonormal frame."""
    helper = np.where((np.abs(w[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    u = _unit(np.cross(w, helper))
    return u, np.cross(w, u)


def _project_out(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    return v - w * np.sum(v * w, axis=1, keepdims=True)


def _quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices `(R,3,3)` of quaternions `(R,4)` (w, x, y, z; normalised here)."""
    from ..robot.poses import quaternion_matrix

    return quaternion_matrix(q, scalar_first=True)


def _straight_orthogonal(prev: np.ndarray, phi: np.ndarray, ortho: np.ndarray) -> np.ndarray:
    """Straight robots' orthogonal axes: along the first axis (a roll joint) or across it (a pitch joint), as in
    arms built on one line; `phi` (R,) in [0, 2 pi) picks which and its sign. After an axis along z: `ortho`."""
    roll = _project_out(np.broadcast_to([0.0, 0.0, 1.0], prev.shape), prev)
    norm = np.linalg.norm(roll, axis=1, keepdims=True)
    roll = roll / np.maximum(norm, 1e-300)
    pitch = np.cross(prev, roll)
    sign = np.where((phi % np.pi < np.pi / 2)[:, None], 1.0, -1.0)
    pick = np.where((phi < np.pi)[:, None], roll, pitch) * sign
    return np.where(norm > 1e-6, pick, ortho)


def _check_share(straight_share: float) -> float:
    share = float(straight_share)
    if not 0.0 <= share <= 1.0:
        raise InvalidArgument(f"straight_share must be in [0, 1], got {straight_share}")
    return share


def sample_raw(dof: int, indices: Iterable[int], seed: int = 0, straight_share: float = 0.0) -> dict:
    """The robots (dof, indices) before canonicalisation, with the labels of every random choice.

    Returns a dict of arrays over the R robots: `w, p (R,n,3)`, `lower, upper, radii (R,n)`, `M (R,4,4)`,
    `link_lengths (R,n)` (canonical path segments, tool last), `zero_link (R,n) bool`, `relation (R,n) int`
    (PARALLEL / ORTHOGONAL / UNIFORM for joints 1.., -1 for joint 0), `wrist (R,) bool`, `straight (R,) bool`.
    """
    share = _check_share(straight_share)
    if not MIN_DOF <= dof <= MAX_DOF:
        raise InvalidArgument(f"dof must be in [{MIN_DOF}, {MAX_DOF}], got {dof}")
    idx = np.asarray(list(indices) if not isinstance(indices, np.ndarray) else indices, dtype=np.int64).reshape(-1)
    if np.any(idx < 0):
        raise InvalidArgument("robot indices must be non-negative")
    n, R = dof, len(idx)
    U, G = _random_blocks(dof, idx, seed)
    rows = np.arange(R)
    straight = U[:, _U_STRAIGHT] < share
    straight_dir = np.where((U[:, _U_STRAIGHT + 1] < 0.5)[:, None], 1.0, -1.0) * np.array([0.0, 0.0, 1.0])

    wrist = (U[:, _U_WRIST] < P_WRIST) if dof in WRIST_DOFS else np.zeros(R, dtype=bool)
    is_wrist_joint = np.zeros((R, n), dtype=bool)
    is_wrist_joint[:, n - 2:] = wrist[:, None]
    n_arm_links = np.where(wrist, n - 2, n)  # links 0..n_arm-1 belong to the arm; wrist robots: n-2, n-1 are wrist links
    is_arm_link = np.arange(n)[None, :] < n_arm_links[:, None]

    # link lengths ------------------------------------------------------------------------------
    zero = U[:, _U_ZERO:_U_ZERO + n] < P_ZERO_LINK
    ug = U[:, _U_GAMMA:_U_GAMMA + 2 * n].reshape(R, n, 2)
    gamma = -np.log1p(-ug[..., 0]) - np.log1p(-ug[..., 1])  # Gamma(DIRICHLET_ALPHA = 2) = sum of two Exp(1)
    zero[:, 0] |= straight  # straight robots: the shoulder on the first axis (so joint 1 is never parallel to it)
    arm_zero = zero & is_arm_link
    all_zero = ~np.any(is_arm_link & ~arm_zero, axis=1)
    if np.any(all_zero):  # at least one arm link must carry length: un-zero the largest draw
        g = np.where(is_arm_link, gamma, -np.inf)
        zero[rows[all_zero], np.argmax(g[all_zero], axis=1)] = False
    wl = U[:, _U_WLEN:_U_WLEN + 2]
    wrist_len = np.stack([WRIST_LINK[0] + (WRIST_LINK[1] - WRIST_LINK[0]) * wl[:, 0],
                          WRIST_TOOL[0] + (WRIST_TOOL[1] - WRIST_TOOL[0]) * wl[:, 1]], 1)
    L = np.zeros((R, n))
    L[wrist, n - 2:] = wrist_len[wrist] * ~zero[wrist, n - 2:]
    arm_share = np.where(is_arm_link & ~zero, gamma, 0.0)
    arm_total = 1.0 - L.sum(axis=1)
    L = np.where(is_arm_link, arm_share / arm_share.sum(axis=1, keepdims=True) * arm_total[:, None], L)

    # axis directions --------------------------------------------------------------------------
    ur = U[:, _U_REL:_U_REL + n]
    relation = np.full((R, n), -1, dtype=np.int64)
    for i in range(1, n):
        probs = np.where(zero[:, i - 1:i], _P_REL_AFTER_ZERO, _P_REL_AFTER_LINK)
        rel = (ur[:, i:i + 1] >= np.cumsum(probs, axis=1)[:, :2]).sum(axis=1)
        relation[:, i] = np.where(is_wrist_joint[:, i], ORTHOGONAL, rel)
    w = np.zeros((R, n, 3))
    w[:, 0] = [0.0, 0.0, 1.0]
    sphere = _unit(G[:, _G_SPHERE:_G_SPHERE + 3 * n].reshape(R, n, 3))
    phi = 2 * np.pi * U[:, _U_PHI:_U_PHI + n]
    for i in range(1, n):
        a, b = _perpendicular_basis(w[:, i - 1])
        ortho = np.cos(phi[:, i:i + 1]) * a + np.sin(phi[:, i:i + 1]) * b
        if np.any(straight):
            ortho = np.where(straight[:, None], _straight_orthogonal(w[:, i - 1], phi[:, i], ortho), ortho)
        rel = relation[:, i:i + 1]
        w[:, i] = np.where(rel == PARALLEL, w[:, i - 1], np.where(rel == ORTHOGONAL, ortho, sphere[:, i]))

    if np.any(straight):  # a link ending at an axis along the first one would have to leave it sideways: drop it
        roll = np.zeros((R, n), dtype=bool)
        roll[:, :n - 1] = (np.abs(w[:, 1:, 2]) > STRAIGHT_ROLL_COS) & (relation[:, 1:] != PARALLEL)
        roll &= straight[:, None] & is_arm_link & ~zero
        arm = np.where(is_arm_link & ~roll, L, 0.0)
        total = arm.sum(axis=1)
        ok = roll.any(axis=1) & (total > 0)
        L[ok] = np.where(is_arm_link[ok], arm[ok] / total[ok, None] * arm_total[ok, None], L[ok])
        zero[ok] |= roll[ok]

    # axis points ----------------------------------------------------------------------------------
    not_par = relation[:, 1:] != PARALLEL
    planar = ~np.any(not_par, axis=1)
    first = np.where(planar, n, 1 + np.argmax(not_par, axis=1))  # first axis not parallel to axis 0
    wk = w[rows, np.minimum(first, n - 1)]
    normal = np.cross(w[:, 0], wk)
    nn = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where((nn > 1e-12) & ~planar[:, None], normal / np.maximum(nn, 1e-300), [1.0, 0.0, 0.0])
    heading_noise = G[:, _G_HEADING:_G_HEADING + 3 * (n + 1)].reshape(R, n + 1, 3) * HEADING_NOISE
    p = np.zeros((R, n, 3))
    heading = normal.copy()
    straight_noise = heading_noise * (STRAIGHT_HEADING_NOISE / HEADING_NOISE)
    for i in range(n - 1):
        aim = np.where(straight[:, None], straight_dir + straight_noise[:, i], heading + heading_noise[:, i])
        d = _project_out(aim, w[:, i + 1])
        dn = np.linalg.norm(d, axis=1, keepdims=True)
        fallback = _unit(_project_out(np.cross(w[:, i + 1], heading_noise[:, i] + [0.3, 0.5, 0.7]), w[:, i + 1]))
        d = np.where(dn > 1e-6, d / np.maximum(dn, 1e-300), fallback)
        d = np.where((i < first)[:, None], normal, d)  # the common normal up to the first non-parallel axis
        p[:, i + 1] = p[:, i] + L[:, i:i + 1] * d
        heading = np.where((L[:, i] > 0)[:, None], d, heading)
    d_tool = np.where(straight[:, None], straight_dir + straight_noise[:, n], heading + heading_noise[:, n])
    d_tool = np.where(planar[:, None], _project_out(d_tool, w[:, 0]), d_tool)  # all axes parallel: keep it planar
    tool = p[:, n - 1] + L[:, n - 1:n] * _unit(d_tool)
    M = np.zeros((R, 4, 4))
    M[:, :3, :3] = _quaternion_matrix(G[:, _G_QUAT:_G_QUAT + 4])
    M[:, :3, 3] = tool
    M[:, 3, 3] = 1.0

    # limits and capsules ------------------------------------------------------------------------
    uh = U[:, _U_HALF:_U_HALF + n]
    half = np.where(is_wrist_joint, WRIST_HALF_RANGE[0] + (WRIST_HALF_RANGE[1] - WRIST_HALF_RANGE[0]) * uh,
                    ARM_HALF_RANGE[0] + (ARM_HALF_RANGE[1] - ARM_HALF_RANGE[0]) * uh)
    r0 = RADIUS_BASE[0] + (RADIUS_BASE[1] - RADIUS_BASE[0]) * U[:, _U_RAD]
    tip = RADIUS_TIP_RATIO[0] + (RADIUS_TIP_RATIO[1] - RADIUS_TIP_RATIO[0]) * U[:, _U_RAD + 1]
    radii = r0[:, None] * (1.0 - (1.0 - tip[:, None]) * np.arange(n)[None, :] / (n - 1))
    return dict(w=w, p=p, lower=-half, upper=half, M=M, radii=radii, link_lengths=L, zero_link=zero,
                relation=relation, wrist=wrist, straight=straight)


def generate_packed(dof: int, count: int, seed: int = 0, start: int = 0, straight_share: float = 0.0) -> PackedChains:
    """Robots `start .. start+count-1` of class `dof`, canonical (reach 1), packed to N_MAX slots."""
    if count < 0 or start < 0:
        raise InvalidArgument("count and start must be non-negative")
    raw = sample_raw(dof, np.arange(start, start + count), seed, straight_share)
    R, n = count, dof
    out = PackedChains(np.zeros((R, N_MAX, 3)), np.zeros((R, N_MAX, 3)), np.zeros((R, N_MAX)), np.zeros((R, N_MAX)),
                       np.zeros((R, 4, 4)), np.full(R, n, dtype=np.int64), np.zeros((R, N_MAX)))
    w, p, lo, hi, M = raw["w"], raw["p"], raw["lower"], raw["upper"], raw["M"]
    for j in range(R):
        c = _core.canonicalize(w[j], p[j], lo[j], hi[j], M[j])
        out.w[j, :n], out.p[j, :n] = c["w"], c["p"]
        out.lower[j, :n], out.upper[j, :n] = c["lower"], c["upper"]
        out.M[j] = c["M"]
        out.radii[j, :n] = raw["radii"][j] * c["scale"]
    return out


def generate(dof: int, count: int, seed: int = 0, start: int = 0, straight_share: float = 0.0) -> list[Chain]:
    """Robots `start .. start+count-1` of class `dof` as canonical `Chain`s of reach 1, named `zoo-<dof>-<index>`."""
    packed = generate_packed(dof, count, seed, start, straight_share)
    chains = []
    for j in range(count):
        c = packed.chain(j)
        c.name = f"zoo-{dof}-{start + j}"
        chains.append(c)
    return chains


# the cached zoo -----------------------------------------------------------------------------------
def _class_path(dof: int, per_class: int, seed: int, straight_share: float = 0.0) -> str:
    straight = f"-straight{straight_share:g}" if straight_share > 0 else ""
    return os.path.join(cache_dir(), f"zoo-v{GENERATOR_VERSION}-seed{seed}-n{per_class}-dof{dof}{straight}.npz")


def _save_class(path: str, packed: PackedChains, dof: int) -> None:
    # unpadded, symmetric limits stored once, M without its constant last row
    atomic_write(path, lambda tmp: np.savez(tmp, version=GENERATOR_VERSION, dof=dof, w=packed.w[:, :dof],
                                            p=packed.p[:, :dof], half=packed.upper[:, :dof], M=packed.M[:, :3],
                                            radii=packed.radii[:, :dof]))


def _load_class(path: str) -> Optional[PackedChains]:
    try:
        with np.load(path) as z:
            if int(z["version"]) != GENERATOR_VERSION:
                return None
            dof, half = int(z["dof"]), z["half"]
            R = half.shape[0]
            out = PackedChains(np.zeros((R, N_MAX, 3)), np.zeros((R, N_MAX, 3)), np.zeros((R, N_MAX)),
                               np.zeros((R, N_MAX)), np.zeros((R, 4, 4)), np.full(R, dof, dtype=np.int64),
                               np.zeros((R, N_MAX)))
            out.w[:, :dof], out.p[:, :dof], out.radii[:, :dof] = z["w"], z["p"], z["radii"]
            out.lower[:, :dof], out.upper[:, :dof] = -half, half
            out.M[:, :3], out.M[:, 3, 3] = z["M"], 1.0
            return out
    except (OSError, ValueError, KeyError):
        return None


def _zoo_class(dof: int, per_class: int, seed: int, cache: bool, progress: bool,
               straight_share: float = 0.0) -> PackedChains:
    path = _class_path(dof, per_class, seed, straight_share)
    if cache and os.path.exists(path):
        packed = _load_class(path)
        if packed is not None and len(packed) == per_class:
            return packed
    chunk = 10_000
    starts = range(0, per_class, chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc=f"zoo {dof}-DoF", unit="chunk")
    packed = PackedChains.concatenate([generate_packed(dof, min(chunk, per_class - s), seed, s, straight_share)
                                      for s in starts])
    if cache:
        _save_class(path, packed, dof)
    return packed


def split_ids(split: str = "train", dofs: Sequence[int] = DOFS, per_class: int = DEFAULT_PER_CLASS) -> tuple[np.ndarray, np.ndarray]:
    """`(dof, index)` arrays of the robots of `split`, in the order `load_zoo` returns them.

    "heldout": indices 0..HELDOUT_PER_CLASS-1 of each class, class after class. "train": the other indices,
    interleaved across classes (index-major), so that every prefix mixes all DoF classes.
    """
    dofs = tuple(int(d) for d in dofs)
    if per_class <= HELDOUT_PER_CLASS:
        raise InvalidArgument(f"per_class must exceed the {HELDOUT_PER_CLASS} held-out robots per class, got {per_class}")
    if split == "heldout":
        return np.repeat(dofs, HELDOUT_PER_CLASS).astype(np.int64), np.tile(np.arange(HELDOUT_PER_CLASS), len(dofs))
    if split == "train":
        idx = np.arange(HELDOUT_PER_CLASS, per_class)
        return np.tile(dofs, len(idx)).astype(np.int64), np.repeat(idx, len(dofs))
    raise InvalidArgument(f"split must be 'train' or 'heldout', got {split!r}")


def load_zoo(split: str = "train", dofs: Sequence[int] = DOFS, per_class: int = DEFAULT_PER_CLASS, seed: int = 0,
             cache: bool = True, progress: bool = False, straight_share: float = 0.0) -> PackedChains:
    """The zoo's `split` ("train" or "heldout") as PackedChains, ordered as `split_ids` says.

    Generates each class once (about 10 s per 100,000 robots) and caches it under `cache_dir()`; concurrent
    processes (DDP ranks) may race on a miss, and each writes the same file atomically.
    The held-out robots are the same for every `per_class`; robot (dof, index) is the same in every split size.
    `straight_share > 0` draws that share of the robots straight (see the module's docstring), cached apart.
    """
    share = _check_share(straight_share)
    dof_ids, index_ids = split_ids(split, dofs, per_class)
    parts = {d: _zoo_class(d, per_class, seed, cache, progress, share) for d in dict.fromkeys(int(x) for x in dofs)}
    pos = {d: k for k, d in enumerate(parts)}
    offsets = np.cumsum([0] + [len(parts[d]) for d in parts])
    allp = PackedChains.concatenate(list(parts.values()))
    rows = offsets[np.array([pos[int(d)] for d in dof_ids], dtype=np.int64)] + index_ids if len(dof_ids) else np.zeros(0, np.int64)
    return allp.subset(rows)
