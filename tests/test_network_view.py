"""The network's view of a chain (`network_view`): ranges of more than a turn capped at one turn around their
middle, in Python and in the C++ Solver alike, and what it buys on an arm with +-2 pi joints (UR5)."""
import numpy as np
import pytest

import morphik
from morphik.learn.checkpoint import load_checkpoint
from morphik.robot.chain import network_view
from morphik.robots import real as robots
from morphik.solve.seeds import ModelSeeds


@pytest.fixture(scope="module")
def ur5():
    e = robots.get("ur5")
    return morphik.Solver(e.pinocchio_model(), tip=e.tip, base=e.base)


def test_ranges_over_a_turn_are_capped_around_their_middle(ur5):
    c = ur5.canonical.chain
    v = network_view(c)
    assert np.any(c.upper - c.lower > 2 * np.pi + 1e-6)  # UR5: +-2 pi joints
    assert np.all(v.upper - v.lower <= 2 * np.pi + 1e-12)
    np.testing.assert_allclose(0.5 * (v.lower + v.upper), 0.5 * (c.lower + c.upper), atol=1e-12)
    assert np.all(v.lower >= c.lower) and np.all(v.upper <= c.upper)
    one_turn = c.upper - c.lower <= 2 * np.pi
    np.testing.assert_array_equal(v.lower[one_turn], c.lower[one_turn])
    np.testing.assert_array_equal(v.w, c.w)
    np.testing.assert_array_equal(v.M, c.M)
    panda = robots.get("panda").chain().canonical().chain  # every range within a turn: the chain itself
    assert network_view(panda) is panda
    # what fine-tuning trains on and the torch path draws from (Solver.packed): the view
    np.testing.assert_array_equal(ur5.packed.upper[0, :c.n], v.upper)
    np.testing.assert_array_equal(ur5.packed.lower[0, :c.n], v.lower)


def test_cpp_and_python_seeds_read_the_same_view(ur5):
    """The C++ Solver's model seeds (its own network_view) match the torch path on the view (within the int8
    rounding), not the torch path on the limits as they are, and stay within one turn of each joint's middle."""
    import torch

    c, v = ur5.canonical.chain, network_view(ur5.canonical.chain)
    rng = np.random.default_rng(0)
    T = c.fk(c.random_q(8, rng))
    z = rng.standard_normal((8, 5, 9)).astype(np.float32)
    theta = np.asarray(ur5._cpp.model_seeds(T, z)).reshape(8, 5, c.n)
    assert np.all(theta >= v.lower - 1e-12) and np.all(theta <= v.upper + 1e-12)
    Tt, zt = torch.as_tensor(T, dtype=torch.float32), torch.from_numpy(z)
    with torch.inference_mode():
        seen = ModelSeeds(ur5.net, c)._draw(Tt, zt)  # ModelSeeds applies the view itself
        blind = ModelSeeds(ur5.net, c, view=False)._draw(Tt, zt)
    d_seen, d_blind = np.abs(theta - seen).mean(), np.abs(theta - blind).mean()
    assert d_seen < 0.05 and d_blind > 5 * d_seen, (d_seen, d_blind)


def test_the_view_makes_the_prior_better_on_plus_minus_two_pi_joints(ur5):
    """Raw best-of-16 on UR5 (5 joints of +-2 pi, beyond the training ranges): the solver's seeds (the view) are
    clearly more accurate than the same network given the limits as they are."""
    c = ur5.canonical.chain
    rng = np.random.default_rng(3)
    T = c.fk(c.random_q(96, rng))

    def raw_error(source):
        th = source(T, 16, np.random.default_rng(1)).reshape(len(T), 16, -1)
        P = c.fk(th.reshape(-1, c.n)).reshape(len(T), 16, 4, 4)
        return np.linalg.norm(P[..., :3, 3] - T[:, None, :3, 3], axis=-1).min(axis=1).mean() / c.reach

    net = load_checkpoint()
    seen = raw_error(ModelSeeds(net, c, noise_scale=1.25))  # the view, applied by ModelSeeds
    blind = raw_error(ModelSeeds(net, c, noise_scale=1.25, view=False))
    assert seen < 0.8 * blind, (seen, blind)
    assert raw_error(ur5.seed_source) < 0.8 * blind  # what solve() draws
    assert raw_error(ModelSeeds(net, network_view(c), noise_scale=1.25)) == seen  # the view is idempotent
