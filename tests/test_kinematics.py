"""Torch FK and pose helpers (morphik.learn.kinematics) against the C++ core."""
import numpy as np
import pytest
import torch

from morphik import _core
from morphik.learn import kinematics
from morphik.robot.chain import Chain
from morphik.learn.tokens import chain_tensors
from morphik.learn.training import toy_chains


@pytest.fixture(scope="module")
def packed():
    return toy_chains(40, seed=3)


def test_fk_matches_core_float64(packed):
    """Torch FK equals the C++ packed FK to 1e-12 in float64."""
    q = np.random.default_rng(0).uniform(packed.lower, packed.upper)
    T_ref = _core.fk_packed(packed.w, packed.p, packed.M, packed.dof, q)
    ch = chain_tensors(packed, dtype=torch.float64)
    T = kinematics.fk(ch.w, ch.p, ch.M, torch.tensor(q)).numpy()
    assert np.abs(T - T_ref).max() < 1e-12


def test_fk_matches_chain_fk(packed):
    """Torch FK of one packed chain equals Chain.fk of the unpadded chain."""
    c: Chain = packed.chain(1)
    q = np.random.default_rng(1).uniform(c.lower, c.upper, size=(7, c.n))
    qp = np.zeros((7, 9)); qp[:, :c.n] = q
    ch = chain_tensors(packed.subset([1] * 7), dtype=torch.float64)
    T = kinematics.fk(ch.w, ch.p, ch.M, torch.tensor(qp)).numpy()
    assert np.abs(T - c.fk(q)).max() < 1e-12


def test_padded_slots_are_identity(packed):
    """Values in padded joint slots do not change FK."""
    i = int(np.flatnonzero(packed.dof == 6)[0])
    ch = chain_tensors(packed.subset([i, i]), dtype=torch.float64)
    q = torch.zeros(2, 9, dtype=torch.float64)
    q[:, :6] = 0.3
    q[1, 6:] = torch.tensor([1.0, -2.0, 3.0])
    T = kinematics.fk(ch.w, ch.p, ch.M, q)
    assert torch.allclose(T[0], T[1], atol=0, rtol=0)


def test_fk_float32_and_gradients(packed):
    """Float32 FK is close to float64 and gradients agree with finite differences."""
    ch64 = chain_tensors(packed.subset([0]), dtype=torch.float64)
    q = torch.tensor(np.random.default_rng(2).uniform(packed.lower[:1], packed.upper[:1]), requires_grad=True)
    ch32 = ch64.to(dtype=torch.float32)
    T32 = kinematics.fk(ch32.w, ch32.p, ch32.M, q.detach().float())
    T64 = kinematics.fk(ch64.w, ch64.p, ch64.M, q)
    assert (T32.double() - T64).abs().max() < 1e-5
    assert torch.autograd.gradcheck(lambda x: kinematics.fk(ch64.w, ch64.p, ch64.M, x), (q,))


def test_quaternion_and_6d_roundtrip():
    """quaternion_from_matrix gives unit quaternions of the right rotation; the 6-D rep recovers R."""
    g = torch.Generator().manual_seed(0)
    qs = torch.nn.functional.normalize(torch.randn(500, 4, generator=g, dtype=torch.float64), dim=-1)
    w, x, y, z = qs.unbind(-1)
    R = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(-1, 3, 3)
    q = kinematics.quaternion_from_matrix(R)
    assert torch.minimum((q - qs).abs().max(-1).values, (q + qs).abs().max(-1).values).max() < 1e-10
    assert (kinematics.matrix_from_6d(kinematics.rotation_6d(R)) - R).abs().max() < 1e-12


def test_pose_error_zero_and_known_angle():
    """pose_error is zero for equal poses and returns the rotation angle between them."""
    T = torch.eye(4, dtype=torch.float64)[None].repeat(2, 1, 1)
    T2 = T.clone()
    a = 0.7
    T2[1, :3, :3] = torch.tensor([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    T2[1, 0, 3] = 0.5
    pos, ori = kinematics.pose_error(T, T2)
    assert pos.tolist() == [0.0, 0.5] and abs(ori[0]) < 1e-12 and abs(ori[1] - a) < 1e-12
