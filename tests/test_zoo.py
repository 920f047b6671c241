"""The procedural zoo follows every rule of the paper's Dataset section, deterministically."""
import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

from morphik.robots import zoo
from morphik.robot.chain import Chain

N = 5000  # robots per class for the distribution tests
DOFS = (6, 7, 8, 9)


@pytest.fixture(scope="module")
def raw():
    return {d: zoo.sample_raw(d, range(N)) for d in DOFS}


@pytest.fixture(scope="module")
def packed():
    return {d: zoo.generate_packed(d, N) for d in DOFS}


def _links(pk, d):
    pts = np.concatenate([pk.p[:, :d], pk.M[:, None, :3, 3]], axis=1)
    return np.linalg.norm(np.diff(pts, axis=1), axis=2)


def _dots(pk, d):
    w = pk.w[:, :d]
    return np.abs(np.einsum("rij,rij->ri", w[:, 1:], w[:, :-1]))


def _wrist(pk, d):
    return np.all(pk.upper[:, d - 2:d] < 0.9, axis=1) if d in zoo.WRIST_DOFS else np.zeros(len(pk), bool)


@pytest.mark.parametrize("d", DOFS)
def test_unit_length_and_canonical(packed, d):
    """Every robot has reach 1 and is a fixed point of the C++ canonical form."""
    pk = packed[d]
    assert np.allclose(_links(pk, d).sum(axis=1), 1.0, atol=1e-12)
    for j in range(0, N, 25):
        c = pk.chain(j)
        assert abs(c.reach - 1.0) < 1e-12
        cc = c.canonical()
        assert abs(cc.scale - 1.0) < 1e-12
        for k in ("w", "p", "lower", "upper", "M"):
            np.testing.assert_allclose(getattr(cc.chain, k), getattr(c, k), atol=1e-12)


@pytest.mark.parametrize("d", DOFS)
def test_canonical_keeps_the_sampled_links(raw, packed, d):
    """Canonicalisation keeps every sampled link length, so the zero links survive exactly."""
    np.testing.assert_allclose(_links(packed[d], d), raw[d]["link_lengths"], atol=1e-12)


@pytest.mark.parametrize("d", DOFS)
def test_zero_link_share(packed, d):
    """35% of the links are zero (adjacent axes intersect), measured on the canonical chains."""
    assert abs(np.mean(_links(packed[d], d) < 1e-12) - zoo.P_ZERO_LINK) < 0.015


@pytest.mark.parametrize("d", DOFS)
def test_axis_relation_shares(packed, d):
    """Axes are 25% parallel / 55% orthogonal / 20% uniform to the previous one (wrist pairs orthogonal), exactly."""
    pk = packed[d]
    dots = _dots(pk, d)
    par, orth = dots > 1 - 1e-12, dots < 1e-12
    assert np.all(par | orth | ((dots > 1e-6) & (dots < 1 - 1e-9)))  # nothing sits near the two exact classes by chance
    wrist_pairs = zoo.P_WRIST * 2 / (d - 1) if d in zoo.WRIST_DOFS else 0.0
    exp_par = zoo.P_PARALLEL * (1 - wrist_pairs)
    exp_orth = zoo.P_ORTHOGONAL * (1 - wrist_pairs) + wrist_pairs
    assert abs(par.mean() - exp_par) < 0.015
    assert abs(orth.mean() - exp_orth) < 0.015
    assert abs(par.mean() - 0.25) < 0.03 and abs(orth.mean() - 0.55) < 0.05  # the acceptance bar, with margin


@pytest.mark.parametrize("d", DOFS)
def test_no_coincident_axes(packed, d):
    """A parallel axis never follows a zero link: no two consecutive joints share one line."""
    par = _dots(packed[d], d) > 1 - 1e-12
    assert not np.any(par & (_links(packed[d], d)[:, :-1] < 1e-12))


@pytest.mark.parametrize("d", DOFS)
def test_wrist_share_and_limits(packed, raw, d):
    """About 30% of 7-9 DoF robots end in a wrist; half-ranges are U[0.9, pi] (arm) and U[0.15, 0.9] (wrist)."""
    pk = packed[d]
    wrist = _wrist(pk, d)
    np.testing.assert_array_equal(wrist, raw[d]["wrist"])
    assert abs(wrist.mean() - (zoo.P_WRIST if d in zoo.WRIST_DOFS else 0.0)) < 0.02
    half = pk.upper[:, :d]
    np.testing.assert_array_equal(pk.lower[:, :d], -half)
    is_w = np.zeros_like(half, bool)
    is_w[:, d - 2:] = wrist[:, None]
    arm, wj = half[~is_w], half[is_w]
    assert arm.min() >= 0.9 and arm.max() <= np.pi
    assert abs(arm.mean() - (0.9 + np.pi) / 2) < 0.02 and abs(arm.std() - (np.pi - 0.9) / np.sqrt(12)) < 0.02
    if d in zoo.WRIST_DOFS:
        assert wj.min() >= 0.15 and wj.max() <= 0.9
        assert abs(wj.mean() - 0.525) < 0.01
        # wrist links are compact and each wrist axis is orthogonal to the one before
        L = _links(pk, d)[wrist]
        assert L[:, -2].max() <= zoo.WRIST_LINK[1] + 1e-12 and L[:, -1].max() <= zoo.WRIST_TOOL[1] + 1e-12
        assert np.all(_dots(pk, d)[wrist][:, -2:] < 1e-12)


@pytest.mark.parametrize("d", (6, 9))
def test_dirichlet_link_shares(raw, d):
    """Non-zero arm links share the arm's length as a Dirichlet(2): each share is Beta(2, 2(k-1)) for k links."""
    r = raw[d]
    L = r["link_lengths"][~r["wrist"]]
    k = np.count_nonzero(L > 0, axis=1)
    for kk in (3, 4, 5):
        rows = L[k == kk]
        s = rows[rows > 0].reshape(len(rows), kk)[:, 0] / rows.sum(axis=1)
        a, b = 2.0, 2.0 * (kk - 1)
        var = a * b / ((a + b) ** 2 * (a + b + 1))
        assert len(s) > 100 and abs(s.mean() - a / (a + b)) < 4 * np.sqrt(var / len(s))
        assert abs(s.var() / var - 1) < 6 * np.sqrt(2 / len(s))


@pytest.mark.parametrize("d", (6, 8))
def test_tool_orientation_uniform(packed, d):
    """The tool orientation is uniform on SO(3): entries have mean 0 and second moment 1/3."""
    R = packed[d].M[:, :3, :3]
    assert np.abs(R.mean(axis=0)).max() < 0.03
    assert np.abs((R ** 2).mean(axis=0) - 1 / 3).max() < 0.03


@pytest.mark.parametrize("d", (6, 9))
def test_capsule_taper(packed, d):
    """Capsule radii start in [0.03, 0.05] of the reach and taper linearly to 60-90% at the tool."""
    r = packed[d].radii[:, :d]
    assert r[:, 0].min() >= 0.03 - 1e-12 and r[:, 0].max() <= 0.05 + 1e-12
    assert np.all(np.diff(r, axis=1) < 0)
    ratio = r[:, -1] / r[:, 0]
    assert ratio.min() >= 0.6 - 1e-12 and ratio.max() <= 0.9 + 1e-12


def _digest(pk) -> str:
    v = np.concatenate([np.round(getattr(pk, k), 9).ravel() + 0.0 for k in ("w", "p", "lower", "upper", "M", "radii")])
    return hashlib.sha1(v.tobytes()).hexdigest()


def test_deterministic_per_index():
    """Robot (dof, index) does not depend on how many are generated, from where, or how often."""
    a = zoo.generate_packed(7, 60)
    b = zoo.generate_packed(7, 20, start=30)
    np.testing.assert_array_equal(a.w[30:50], b.w)
    np.testing.assert_array_equal(a.M[30:50], b.M)
    assert _digest(a) == _digest(zoo.generate_packed(7, 60))
    chains = zoo.generate(7, 3, start=30)
    assert [c.name for c in chains] == ["zoo-7-30", "zoo-7-31", "zoo-7-32"] and isinstance(chains[0], Chain)
    np.testing.assert_array_equal(chains[1].p, a.p[31, :7])


def test_deterministic_across_processes():
    """A fresh interpreter generates bit-identical robots."""
    code = ("import hashlib, numpy as np; from morphik import zoo; pk = zoo.generate_packed(9, 40, seed=3);"
            "print(hashlib.sha1(b''.join(np.ascontiguousarray(getattr(pk, k)).tobytes() for k in "
            "('w','p','lower','upper','M','radii'))).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    pk = zoo.generate_packed(9, 40, seed=3)
    here = hashlib.sha1(b"".join(np.ascontiguousarray(getattr(pk, k)).tobytes()
                                 for k in ("w", "p", "lower", "upper", "M", "radii"))).hexdigest()
    assert out == here


def test_raw_golden_values():
    """The raw (pre-canonical) generator gives the recorded robot: a change must bump GENERATOR_VERSION."""
    r = zoo.sample_raw(8, [0, 12345], seed=0)
    v = np.concatenate([np.round(r[k], 8).ravel() + 0.0 for k in ("w", "p", "upper", "M", "radii")])
    assert zoo.GENERATOR_VERSION == 1
    assert hashlib.sha1(v.tobytes()).hexdigest()[:16] == GOLDEN_V1


GOLDEN_V1 = "a0c01ea89fadc70f"


def test_seed_changes_robots():
    """Different seeds give different robots."""
    assert not np.allclose(zoo.generate_packed(6, 5, seed=0).w, zoo.generate_packed(6, 5, seed=1).w)


def test_load_zoo_splits(tmp_path, monkeypatch):
    """Held-out robots are indices 0..199 of each class, never in train; train interleaves classes; the cache round-trips."""
    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path))
    per = 260
    train = zoo.load_zoo("train", per_class=per)
    held = zoo.load_zoo("heldout", per_class=per)
    assert len(train) == 4 * (per - 200) and len(held) == 800
    np.testing.assert_array_equal(train.dof[:8], [6, 7, 8, 9, 6, 7, 8, 9])
    d_ids, i_ids = zoo.split_ids("train", per_class=per)
    assert i_ids.min() == zoo.HELDOUT_PER_CLASS
    for d in DOFS:
        ref = zoo.generate_packed(d, 200)
        np.testing.assert_array_equal(held.w[held.dof == d], ref.w)
        np.testing.assert_array_equal(train.p[train.dof == d], zoo.generate_packed(d, per - 200, start=200).p)
    assert len(os.listdir(tmp_path)) == 4
    again = zoo.load_zoo("train", per_class=per)  # from the cache
    for k in ("w", "p", "lower", "upper", "M", "dof", "radii"):
        np.testing.assert_array_equal(getattr(again, k), getattr(train, k))
    sub = zoo.load_zoo("heldout", dofs=(8,), per_class=per)
    assert len(sub) == 200 and np.all(sub.dof == 8)
    with pytest.raises(ValueError):
        zoo.load_zoo("test", per_class=per)
    with pytest.raises(ValueError):
        zoo.load_zoo("train", per_class=100)


# straight robots (opt-in) -----------------------------------------------------------------------------------
def _axis_distance(pk, d):
    """Distance of each robot's zero-configuration tip from its first axis (reach 1)."""
    w, p, tip = pk.w[:, 0], pk.p[:, 0], pk.M[:, :3, 3]
    v = tip - p
    return np.linalg.norm(v - np.sum(v * w, axis=1, keepdims=True) * w, axis=1)


@pytest.mark.parametrize("d", DOFS)
def test_straight_robots_stretch_along_the_first_axis(packed, d):
    """`straight_share=1`: canonical robots of reach 1 whose zero configuration's tip lies near the first axis,
    far closer than the default zoo's (section 14 of results/orientation.md: Jaco's 0.01 is rare there)."""
    n = 600
    st = zoo.generate_packed(d, n, straight_share=1.0)
    assert np.allclose(_links(st, d).sum(axis=1), 1.0, atol=1e-12)
    for j in range(0, n, 60):
        cc = st.chain(j).canonical()
        assert abs(cc.scale - 1.0) < 1e-12
        np.testing.assert_allclose(cc.chain.p, st.chain(j).p, atol=1e-12)
    near, default = _axis_distance(st, d), _axis_distance(packed[d], d)
    assert np.median(near) < 0.2 < 0.5 < np.median(default)
    assert np.mean(near < 0.05) > 0.15 > 0.02 > np.mean(default < 0.05)
    raw = zoo.sample_raw(d, range(n), straight_share=1.0)
    assert raw["straight"].all() and np.all(raw["zero_link"][:, 0])   # the shoulder on the first axis
    assert np.all(raw["lower"] == -raw["upper"])                       # limits as the default zoo's
    assert not np.any((_dots(st, d) > 1 - 1e-12) & (_links(st, d)[:, :-1] < 1e-12))  # no two joints on one line


@pytest.mark.parametrize("d", (7, 9))
def test_straight_share_draws_that_share_and_leaves_the_others(packed, d):
    """A share of 0.3 makes about 30% of the robots straight, each decided by its own index, and every other
    robot is exactly the default zoo's."""
    raw = zoo.sample_raw(d, range(N), straight_share=0.3)
    assert abs(raw["straight"].mean() - 0.3) < 0.03
    mixed = zoo.generate_packed(d, N, straight_share=0.3)
    keep = ~raw["straight"]
    for k in ("w", "p", "lower", "upper", "M", "radii"):
        np.testing.assert_array_equal(getattr(mixed, k)[keep], getattr(packed[d], k)[keep])
    assert not np.allclose(mixed.p[~keep], packed[d].p[~keep])
    some = zoo.sample_raw(d, range(N)[::7], straight_share=0.3)["straight"]
    np.testing.assert_array_equal(some, raw["straight"][::7])
    assert not zoo.sample_raw(d, range(50))["straight"].any()


def test_straight_share_is_checked_and_cached_apart(tmp_path, monkeypatch):
    """A share outside [0, 1] is refused; a straight zoo has its own cache file, and the default's is untouched."""
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="straight_share"):
            zoo.sample_raw(6, [0], straight_share=bad)
        with pytest.raises(ValueError, match="straight_share"):
            zoo.load_zoo("train", per_class=210, straight_share=bad)
    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path))
    per = 230
    base = zoo.load_zoo("train", dofs=(6,), per_class=per)
    st = zoo.load_zoo("train", dofs=(6,), per_class=per, straight_share=0.5)
    assert len(os.listdir(tmp_path)) == 2
    np.testing.assert_array_equal(st.p, zoo.generate_packed(6, per - 200, start=200, straight_share=0.5).p)
    again = zoo.load_zoo("train", dofs=(6,), per_class=per)
    np.testing.assert_array_equal(again.p, base.p)
