"""Capsule self-collision in torch, batched on any device: the same rule as the C++ core's
`self_collision_packed` (cpp/src/capsules.cpp), so training data can be filtered where it is made (GPU).

The rule, per chain of `n = dof` joints at configuration q:

- link points: point k < n is axis point k moved by the joints before it, point n is the tool position;
  capsule k runs from link point k to k+1 with radius `radii[k]`;
- capsules shorter than `LENGTH_TOL` times the chain's total length are dropped (their neighbours' end caps
  cover them);
- two kept capsules are checked unless they are consecutive among the kept ones, or the links strictly
  between them are shorter in total than the sum of their radii (they touch at every configuration);
- the distance is the minimum over the checked pairs of segment distance minus both radii (+inf when no pair
  is checked); a configuration collides when it is below `margin`.

Segment distance follows Ericson (Real-Time Collision Detection, 5.1.9) branch for branch, as the C++ does,
so float64 results agree with the core to rounding. Works in float32 too (verdicts then differ only for
distances within float32 rounding of the margin).
"""
from __future__ import annotations

from typing import Optional

import torch

__all__ = ["LENGTH_TOL", "link_points", "segment_distance", "self_collision_distance", "self_collision"]

LENGTH_TOL = 1e-9
"""Relative link length below which a capsule is dropped (the core's `kLengthTol`)."""

_PAIRS: dict = {}


def _pairs(n: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    key = (n, str(device))
    if key not in _PAIRS:
        i, j = torch.triu_indices(n, n, offset=2)
        _PAIRS[key] = (i.to(device), j.to(device))
    return _PAIRS[key]


def _rodrigues(w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    # same entries as the core's axis_rotation (and morphik.learn.kinematics.rodrigues for unit w)
    s, c = torch.sin(q), torch.cos(q)
    v = 1.0 - c
    x, y, z = w.unbind(-1)
    return torch.stack([c + x * x * v, x * y * v - z * s, x * z * v + y * s,
                        y * x * v + z * s, c + y * y * v, y * z * v - x * s,
                        z * x * v - y * s, z * y * v + x * s, c + z * z * v], -1).reshape(*w.shape[:-1], 3, 3)


def link_points(w: torch.Tensor, p: torch.Tensor, M: torch.Tensor, dof: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Link points `(B, N+1, 3)` of packed chains: point k < dof is axis point k moved by the joints before it,
    points k >= dof are the tool position (so capsules k >= dof have zero length).

    Args: w, p (B,N,3); M (B,4,4); dof (B,); q (B,N) [rad] (padded slots ignored).
    """
    B, N = q.shape
    R_j = _rodrigues(w, q)                                                # (B,N,3,3)
    t_j = p - (R_j @ p[..., None])[..., 0]                                # (I - R) p
    R = torch.eye(3, dtype=w.dtype, device=w.device).expand(B, 3, 3)
    t = torch.zeros(B, 3, dtype=w.dtype, device=w.device)
    pts = []
    for i in range(N):
        pts.append((R @ p[:, i, :, None])[..., 0] + t)
        t = t + (R @ t_j[:, i, :, None])[..., 0]
        R = R @ R_j[:, i]
    tool = (R @ M[:, :3, 3:])[..., 0] + t
    pts.append(tool)
    pts = torch.stack(pts, 1)                                             # (B,N+1,3)
    k = torch.arange(N + 1, device=w.device)[None, :]
    return torch.where((k >= dof[:, None])[..., None], tool[:, None, :], pts)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a * b).sum(-1)


def segment_distance(p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Distances `(...)` between segments [p1,q1] and [p2,q2] (each `(..., 3)`), robust for degenerate segments."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    cc, b = _dot(d1, r), _dot(d1, d2)
    eps = 1e-300 if p1.dtype == torch.float64 else 1e-30
    a_pt, e_pt = a <= eps, e <= eps
    one = torch.ones_like(a)
    a_s, e_s = torch.where(a_pt, one, a), torch.where(e_pt, one, e)      # safe divisors
    denom = a * e - b * b
    ok = denom > 1e-14 * a * e
    s_gen = torch.where(ok, ((b * f - cc * e) / torch.where(ok, denom, one)).clamp(0.0, 1.0), torch.zeros_like(a))
    t_gen = (b * s_gen + f) / e_s
    s_lo = (-cc / a_s).clamp(0.0, 1.0)                                    # t clamped to 0
    s_hi = ((b - cc) / a_s).clamp(0.0, 1.0)                               # t clamped to 1
    s = torch.where(t_gen < 0, s_lo, torch.where(t_gen > 1, s_hi, s_gen))
    t = t_gen.clamp(0.0, 1.0)
    # degenerate segments: a point against a segment (or a point)
    s = torch.where(e_pt, s_lo, s)
    t = torch.where(e_pt, torch.zeros_like(t), t)
    s = torch.where(a_pt, torch.zeros_like(s), s)
    t = torch.where(a_pt, (f / e_s).clamp(0.0, 1.0), t)
    t = torch.where(a_pt & e_pt, torch.zeros_like(t), t)
    diff = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return torch.linalg.vector_norm(diff, dim=-1)


def self_collision_distance(w: torch.Tensor, p: torch.Tensor, M: torch.Tensor, dof: torch.Tensor, q: torch.Tensor,
                            radii: torch.Tensor) -> torch.Tensor:
    """Minimum capsule surface distance `(B,)` over the checked pairs (+inf when none); see the module docstring.

    Args: packed chains w, p (B,N,3), M (B,4,4), dof (B,), configurations q (B,N) [rad], radii (B,N).
    """
    B, N = q.shape
    pts = link_points(w, p, M, dof, q)
    seg = pts[:, 1:] - pts[:, :-1]
    length = torch.linalg.vector_norm(seg, dim=-1)                        # (B,N), 0 beyond dof
    total = length.sum(-1, keepdim=True)
    tiny = 1e-300 if q.dtype == torch.float64 else 1e-30
    # below float64, a zero-length link comes out at rounding level: drop at a tolerance above that
    tol = LENGTH_TOL if q.dtype == torch.float64 else max(LENGTH_TOL, 64 * torch.finfo(q.dtype).eps)
    kept = length > tol * total.clamp_min(tiny)
    kept &= torch.arange(N, device=q.device)[None, :] < dof[:, None]
    rank = torch.cumsum(kept.to(torch.int64), dim=-1)                     # kept capsules up to and including k
    csum = torch.cat([torch.zeros_like(length[:, :1]), torch.cumsum(length, -1)], -1)   # (B,N+1)
    i, j = _pairs(N, q.device)
    between = csum[:, j] - csum[:, i + 1]                                 # links strictly between i and j
    ri, rj = radii[:, i].to(q.dtype), radii[:, j].to(q.dtype)
    check = kept[:, i] & kept[:, j] & ((rank[:, j] - rank[:, i]) >= 2) & ~(between < ri + rj)
    d = segment_distance(pts[:, i], pts[:, i + 1], pts[:, j], pts[:, j + 1]) - ri - rj
    d = torch.where(check, d, torch.full_like(d, float("inf")))
    return d.min(-1).values if d.shape[-1] else torch.full((B,), float("inf"), dtype=q.dtype, device=q.device)


def self_collision(w: torch.Tensor, p: torch.Tensor, M: torch.Tensor, dof: torch.Tensor, q: torch.Tensor,
                   radii: torch.Tensor, margin: float = 0.0, dtype: Optional[torch.dtype] = None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(collides (B,) bool, min_distance (B,)) of packed chains, like `_core.self_collision_packed`.

    `dtype` casts the inputs first (default: q's dtype); float64 reproduces the core to rounding.
    """
    dt = dtype or q.dtype
    w, p, M, q, radii = (x.to(dt) for x in (w, p, M, q, radii))
    dist = self_collision_distance(w, p, M, dof, q, radii)
    return dist < margin, dist
