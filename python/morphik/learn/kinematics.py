"""Differentiable batched forward kinematics in torch over packed chains, and the pose helpers the loss uses.

Same maths as the C++ core (docs/ARCHITECTURE.md): `T(q) = exp([S_1] q_1) ... exp([S_n] q_n) M` with
`S_i = (w_i, -w_i x p_i)`. For a revolute screw, `exp([S] q)` rotates by `R = Rodrigues(w, q)` about the line
through `p`, i.e. translation `(I - R) p`. A zero screw (padded slot, w = p = 0) is the identity, so packed
chains need no mask here. Works on CPU or CUDA, float32 or float64 (whatever the inputs are).
"""
from __future__ import annotations

import torch

__all__ = ["fk", "rodrigues", "quaternion_from_matrix", "rotation_6d", "matrix_from_6d", "pose_error"]


def rodrigues(w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Rotations `(..., 3, 3)` by angles `q (...)` [rad] about directions `w (..., 3)` (unit, or zero -> identity)."""
    s, c = torch.sin(q)[..., None, None], torch.cos(q)[..., None, None]
    x, y, z = w.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*w.shape[:-1], 3, 3)
    wwT = w[..., :, None] * w[..., None, :]
    eye = torch.eye(3, dtype=w.dtype, device=w.device)
    K2 = wwT - (w * w).sum(-1)[..., None, None] * eye  # = K @ K, and 0 for w = 0
    return eye + s * K + (1.0 - c) * K2


def fk(w: torch.Tensor, p: torch.Tensor, M: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Tool poses `(B,4,4)` of packed chains.

    Args:
        w: (B, n, 3) unit axis directions (zero in padded slots).
        p: (B, n, 3) axis points.
        M: (B, 4, 4) home tool poses.
        q: (B, n) joint angles [rad] (padded slots are ignored because their screw is zero).
    """
    R_j = rodrigues(w, q)                                              # (B, n, 3, 3)
    t_j = p - (R_j @ p[..., None])[..., 0]                             # (B, n, 3) = (I - R) p
    R, t = R_j[:, 0], t_j[:, 0]
    for i in range(1, w.shape[1]):
        t = t + (R @ t_j[:, i, :, None])[..., 0]
        R = R @ R_j[:, i]
    R_out = R @ M[:, :3, :3]
    t_out = t + (R @ M[:, :3, 3:])[..., 0]
    T = torch.zeros(w.shape[0], 4, 4, dtype=w.dtype, device=w.device)
    T[:, :3, :3] = R_out
    T[:, :3, 3] = t_out
    T[:, 3, 3] = 1.0
    return T


def rotation_6d(R: torch.Tensor) -> torch.Tensor:
    """The continuous 6-D rotation representation `(..., 6)`: the first two columns of `R (..., 3, 3)`."""
    return R[..., :, :2].transpose(-1, -2).reshape(*R.shape[:-2], 6)


def matrix_from_6d(r6: torch.Tensor) -> torch.Tensor:
    """Rotation matrices `(..., 3, 3)` from 6-D representations (Gram-Schmidt on the two columns)."""
    a, b = r6[..., :3], r6[..., 3:]
    x = torch.nn.functional.normalize(a, dim=-1)
    y = torch.nn.functional.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def quaternion_from_matrix(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions `(..., 4)` as (w, x, y, z) from rotations `(..., 3, 3)`; differentiable, sign arbitrary.

    Computes the four Shepperd candidates and keeps the best-conditioned one per rotation.
    """
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    diag = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    root = torch.sqrt(torch.clamp(diag, min=1e-12))                    # 2|q_k| for each candidate k
    cand = torch.stack([
        torch.stack([diag[..., 0], m21 - m12, m02 - m20, m10 - m01], -1),
        torch.stack([m21 - m12, diag[..., 1], m10 + m01, m02 + m20], -1),
        torch.stack([m02 - m20, m10 + m01, diag[..., 2], m12 + m21], -1),
        torch.stack([m10 - m01, m20 + m02, m21 + m12, diag[..., 3]], -1),
    ], -2) / (2.0 * root[..., None])                                   # (..., 4 candidates, 4)
    best = diag.argmax(-1)
    q = torch.gather(cand, -2, best[..., None, None].expand(*best.shape, 1, 4))[..., 0, :]
    return torch.nn.functional.normalize(q, dim=-1)


def pose_error(T: torch.Tensor, T_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position error norms (length unit) and rotation angles (rad) between poses `(..., 4, 4)`."""
    pos = torch.linalg.norm(T[..., :3, 3] - T_target[..., :3, 3], dim=-1)
    R_rel = T[..., :3, :3].transpose(-1, -2) @ T_target[..., :3, :3]
    cos = (R_rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) * 0.5
    sin = 0.5 * torch.linalg.norm(torch.stack([R_rel[..., 2, 1] - R_rel[..., 1, 2], R_rel[..., 0, 2] - R_rel[..., 2, 0],
                                               R_rel[..., 1, 0] - R_rel[..., 0, 1]], -1), dim=-1)
    return pos, torch.atan2(sin, cos)
