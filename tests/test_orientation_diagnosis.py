"""The orientation diagnosis (morphik.bench.orientation): the facts its report rests on."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from morphik.learn import kinematics
from morphik.bench.orientation import Draws, half_angle_deg, robot_group, select, uniform_draws
from morphik.bench.orientation.wrist import _split, wrist_resolve


def _random_rotations(n, rng):
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


def test_half_angle_is_the_quaternion_distance():
    """arccos |<q1, q2>| equals half the full rotation angle of R1^T R2, and never exceeds 90 degrees."""
    rng = np.random.default_rng(0)
    R1, R2 = _random_rotations(500, rng), _random_rotations(500, rng)
    T1, T2 = np.tile(np.eye(4), (500, 1, 1)), np.tile(np.eye(4), (500, 1, 1))
    T1[:, :3, :3], T2[:, :3, :3] = R1, R2
    _, full = kinematics.pose_error(torch.from_numpy(T1), torch.from_numpy(T2))
    q1 = kinematics.quaternion_from_matrix(torch.from_numpy(R1)).numpy()
    q2 = kinematics.quaternion_from_matrix(torch.from_numpy(R2)).numpy()
    quat = np.degrees(np.arccos(np.clip(np.abs(np.sum(q1 * q2, axis=1)), 0, 1)))
    np.testing.assert_allclose(half_angle_deg(full.numpy()), quat, atol=1e-5)
    assert quat.max() <= 90.0 and np.degrees(full.numpy()).max() > 150.0


def test_selection_rules_pick_what_they_say():
    """Each rule picks the column of its own score: the solver's rule weighs 1 mm (robot units) like 1 degree."""
    ep = np.array([[0.010, 0.002, 0.030]])          # fractions of a 1 m reach: 10 mm, 2 mm, 30 mm
    eo = np.radians([[1.0, 20.0, 0.5]])
    d = Draws(np.zeros(1, dtype=np.int64), None, None, None, ep, eo)
    assert select(d, "position")[0] == 1 and select(d, "orientation")[0] == 2
    assert select(d, "rule", np.ones(1))[0] == 0        # 10 + 1 < 2 + 20 < 30 + 0.5
    assert select(d, "pose")[0] == 0 and select(d, "none")[0] == 0
    with pytest.raises(ValueError):
        select(d, "nearest")


def test_wrist_split_composes_to_the_chain():
    """The arm part (identity tool) times the wrist part (the chain's tool) is the chain's FK, for any split."""
    g = robot_group("heldout", per_class=1)
    rng = np.random.default_rng(1)
    for r in range(len(g)):
        chain = g.chains.chain(r)
        q = chain.random_q(5, rng)
        for k in (2, 3):
            head, tail = _split(chain, k)
            np.testing.assert_allclose(head.fk(q[:, :-k]) @ tail.fk(q[:, -k:]), chain.fk(q), atol=1e-12)


def test_wrist_resolve_reaches_orientation_when_the_draws_are_exact(monkeypatch):
    """A prior that returns the target's own configuration leaves nothing to re-solve: orientation stays ~0 and
    the tool does not move, though restarts find other wrist solutions of the same orientation."""
    import morphik.bench.orientation.wrist as wrist

    g = robot_group("heldout", per_class=1)
    d = uniform_draws(g, 4, np.random.default_rng(2))
    exact = Draws(d.idx, d.q, d.T, np.repeat(d.q[:, None], 16, axis=1), d.ep * 0, d.eo * 0)
    monkeypatch.setattr(wrist, "prior_draws", lambda net, group, per, rng: exact)
    out = wrist_resolve(None, g, 4, restarts=2, steps=10)
    for tag in ("local", "global"):   # restarts find other wrist solutions of equal orientation: not taken
        assert out[f"ori_{tag}"]["full_mean"] < 1e-4 and out[f"move_{tag}"]["mean"] < 1e-6


def test_parse_variant_reads_anchor_weights_and_refuses_others():
    from morphik.bench.orientation.finetune_weights import parse_variant
    from morphik.errors import InvalidArgument

    assert parse_variant("lambda_anchor=1,w_ori=2") == {"lambda_anchor": 1.0, "w_ori": 2.0}
    assert parse_variant("") == {}
    with pytest.raises(InvalidArgument, match="unknown anchor weight"):
        parse_variant("w_orientation=2")
    with pytest.raises(ValueError, match="key=value"):
        parse_variant("w_ori")


def test_finetune_weights_measures_each_variant_on_the_same_targets(monkeypatch):
    """Every variant starts from the same weights and targets (equal 'before'); weights of 0 on both terms leave
    the network as it was (equal 'after'), the default weights move it."""
    from morphik.learn import finetune
    from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
    from morphik.bench.orientation.finetune_weights import finetune_weights

    monkeypatch.setattr(finetune, "ADAPT_STEPS_ONE_STEP", 3)
    monkeypatch.setattr(finetune, "ADAPT_BATCH_SIZE_ONE_STEP", 16)
    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    rows = finetune_weights(["ur5"], [{}, {"lambda_anchor": 0.0, "lambda_fk": 0.0}], targets=8, distinct_targets=1,
                            checkpoint=net)
    assert [r["variant"] for r in rows] == [{}, {"lambda_anchor": 0.0, "lambda_fk": 0.0}]
    assert rows[0]["before"] == rows[1]["before"]
    assert rows[1]["after"] == rows[1]["before"] and rows[0]["after"] != rows[0]["before"]


def test_axis_distance_is_the_tips_distance_from_joint_one():
    """A chain stretched along joint 1's axis has its tip on the axis (distance 0); one stretched sideways has it a
    whole reach away; the catalogue's Jaco lies within 2% of its reach (results/orientation.md, section 14)."""
    from morphik import Solver, robots
    from morphik.bench.orientation.zero_configuration import axis_distance

    def chain(tip):
        M = np.eye(4)
        M[:3, 3] = tip
        return SimpleNamespace(w=np.array([[0.0, 0.0, 1.0]]), p=np.zeros((1, 3)), M=M, reach=np.linalg.norm(tip))

    assert axis_distance(chain([0.0, 0.0, -1.0])) == pytest.approx(0.0, abs=1e-12)
    assert axis_distance(chain([0.6, 0.8, 0.0])) == pytest.approx(1.0)
    e = robots.get("kinova_jaco2_j2s6s200")
    jaco = Solver(e.urdf, e.tip, base=e.base, seeds="uniform").canonical.chain
    assert axis_distance(jaco) < 0.02


def test_zero_configuration_bins_hold_every_robot_once():
    """The generated rows count each robot in exactly one bin, with errors in range."""
    from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
    from morphik.bench.orientation.zero_configuration import generated_rows

    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"])).eval()
    rows = generated_rows(net, per_class=6, targets=2)
    bins, total = [r for r in rows if not r.get("all")], rows[-1]
    assert sum(r["robots"] for r in bins) == 12 and total["all"] and total["robots"] == 12
    assert all(0 <= r["pos"] < 200 and 0 <= r["ori"] <= 180 for r in rows)
    assert total["pos"] == pytest.approx(sum(r["pos"] * r["robots"] for r in bins) / 12)


def test_straight_rows_pair_priors_on_the_same_robots_and_targets():
    """Part 15: straight held-out robots lie nearer their first axis than the default ones; the same seed gives
    the same numbers for the same prior and other numbers for another; the catalogue splits at NEAR_AXIS (Jaco
    near, UR5 far)."""
    from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
    from morphik.bench.orientation.zero_configuration import NEAR_AXIS, straight_rows

    nets = []
    for k in (0, 1):
        torch.manual_seed(k)
        net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"])).eval()
        with torch.no_grad():   # AdaLN-Zero starts every head at the identity: give each net its own function
            for p in net.parameters():
                p.normal_(0.0, 0.2)
        nets.append(net)
    names = ["kinova_jaco2_j2s6s200", "ur5"]
    a, again, b = (straight_rows(n, names, per_class=3, targets=2, arm_targets=2) for n in (nets[0], nets[0], nets[1]))
    assert a == again and a != b
    assert a["generated"][-1]["robots"] == 12
    assert [r["robot"] for r in a["catalogue"]] == names
    assert a["catalogue"][0]["distance"] < NEAR_AXIS <= a["catalogue"][1]["distance"]
    assert a["summary"]["near"]["arms"] == 1 and a["summary"]["far"]["arms"] == 1
    assert a["summary"]["near"]["pos"] == a["catalogue"][0]["pos"]
