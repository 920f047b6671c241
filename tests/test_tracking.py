"""Tracking (`solve(..., q_init=...)`): a nearby start gives a solution near it, not just any solution, and a
path followed step by step stays on its branch. Judged by Pinocchio's FK; seeds uniform (the tracking path
draws none when the start polishes into spec)."""
import numpy as np
import pinocchio as pin
import pytest

from morphik import Solver
from morphik.robots import real as robots

NEAR_RAD = 0.02  # the start's offset from a solution: up to this much in every joint
WITHIN_RAD = 0.1  # the stated bound: the solution lies this close to the start in every joint


def pin_pose(s, q):
    data = s.pin_model.createData()
    pin.framesForwardKinematics(s.pin_model, data, q)
    return data.oMf[s.pin_model.getFrameId(s.base)].actInv(data.oMf[s.pin_model.getFrameId(s.tip)]).homogeneous


def converged_by_pinocchio(s, q, T):
    o = s.options
    return all(np.linalg.norm(P[:3, 3] - X[:3, 3]) < o.position_tolerance
               and np.linalg.norm(pin.log3(P[:3, :3].T @ X[:3, :3])) < o.orientation_tolerance
               for P, X in zip((pin_pose(s, qq) for qq in q), T))


@pytest.mark.parametrize("name", ["ur5", "panda", "talos_torso_left_arm"])
def test_a_nearby_q_init_gives_a_solution_within_a_tenth_of_a_radian_of_it(name):
    """32 targets, each with a start up to 0.02 rad off one of its solutions in every joint: every solve converges
    by Pinocchio's FK and returns joint angles within 0.1 rad of its start in every joint."""
    e = robots.get(name)
    s = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds="uniform")
    c = s.chain
    rng = np.random.default_rng(0)
    lo, hi = c.lower + 0.1, c.upper - 0.1
    goal = rng.uniform(lo, hi, (32, c.n))
    T = np.stack([pin_pose(s, q) for q in c.to_pinocchio_q(goal)])
    start = goal + rng.uniform(-NEAR_RAD, NEAR_RAD, goal.shape)
    res = s.solve(T, q_init=c.to_pinocchio_q(start), seed=1)
    assert res.converged.all() and converged_by_pinocchio(s, res.q, T)
    far = np.abs(res.joint_angles - start).max(axis=1)
    assert far.max() < WITHIN_RAD, f"solutions up to {far.max():.3f} rad from their start"


def test_following_a_path_step_by_step_stays_on_its_branch():
    """Panda along a straight joint-space path (60 targets, 0.01 rad per joint per step), each solve started from
    the previous solution: every step converges by Pinocchio's FK, no step moves a joint by more than 0.03 rad,
    and the solutions never leave the path's configurations by more than 0.1 rad."""
    e = robots.get("panda")
    s = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, seeds="uniform")
    c = s.chain
    rng = np.random.default_rng(2)
    q0 = rng.uniform(c.lower + 0.8, c.upper - 0.8)
    v = rng.choice([-1.0, 1.0], size=c.n) * 0.01
    path = q0 + np.arange(60)[:, None] * v
    assert c.within_limits(path).all()
    T = np.stack([pin_pose(s, q) for q in c.to_pinocchio_q(path)])
    q = c.to_pinocchio_q(path[0])
    prev = path[0]
    for k in range(60):
        res = s.solve(T[k], q_init=q, seed=k)
        assert res.converged[0] and converged_by_pinocchio(s, res.q, T[k:k + 1]), f"step {k}"
        a = res.joint_angles[0]
        assert np.abs(a - prev).max() <= 0.03, f"step {k} jumped {np.abs(a - prev).max():.3f} rad"
        assert np.abs(a - path[k]).max() <= WITHIN_RAD, f"step {k}: {np.abs(a - path[k]).max():.3f} rad off the path"
        q, prev = res.q, a
