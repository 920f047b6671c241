"""Canonical form invariance at scale: identical robots give identical canonical parameters and fingerprints
whatever their base frame, joint-axis signs and joint zeros; FK of every generated chain equals Pinocchio's.

The default hypothesis profile keeps this file fast; `CI=true` selects the `ci` profile (tests/conftest.py),
which runs at least 10,000 generated chains through each property.
"""
import numpy as np
import pytest

from morphik import Chain

Z, Y = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])


def srs_arm(heights=(0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.1), tool=1.3):
    """A straight S-R-S 7-DoF arm: axes z, y, z, y, z, y, z, every joint offset along z, symmetric limits."""
    w = np.array([Z, Y, Z, Y, Z, Y, Z])
    p = np.array([[0.0, 0.0, h] for h in heights])
    lim = np.array([2.9, 2.0, 2.9, 2.0, 2.9, 2.0, 2.9])
    M = np.eye(4)
    M[2, 3] = tool
    return Chain(w, p, -lim, lim, M, name="srs")


def test_straight_srs_arm_with_every_axis_reversed_has_identical_canonical_parameters():
    """The S-R-S arm and its twin with every joint axis reversed are the same robot: same canonical form."""
    a = srs_arm()
    b = Chain(-a.w, a.p, -a.upper, -a.lower, a.M, name="srs reversed")
    ca, cb = a.canonical(), b.canonical()
    assert np.abs(ca.chain.parameter_vector() - cb.chain.parameter_vector()).max() < 1e-9
    assert ca.fingerprint() == cb.fingerprint()
    # and each still maps back onto its own robot
    q = a.random_q(20, np.random.default_rng(0))
    for c, cc, qq in ((a, ca, q), (b, cb, -q)):
        assert np.abs(cc.to_original_pose(cc.chain.fk(cc.to_canonical_q(qq))) - c.fk(qq)).max() < 1e-12


# generated chains -------------------------------------------------------------------------------------------
# Geometry is exactly parallel / intersecting / coincident where a relation is wanted and generic (random
# directions and points, far from those relations) elsewhere: the form's thresholds are 1e-9, so invariance is
# undefined in between.
import pinocchio as pin  # noqa: E402
from hypothesis import assume, given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

KINDS = ("straight", "spherical_wrist", "all_parallel", "coincident", "zero_links", "mixed")
X = np.array([1.0, 0.0, 0.0])


def unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotation(rng):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


def perpendicular(rng, w):
    """A unit direction exactly (to rounding) perpendicular to w."""
    v = np.cross(w, unit(rng))
    return v / np.linalg.norm(v)


def sign(rng):
    return 1.0 if rng.random() < 0.5 else -1.0


def limits(rng, n, symmetric):
    """Bounded joints (random or symmetric ranges) and a few continuous ones ([-pi, pi], never shifted)."""
    continuous = rng.random(n) < 0.15
    if symmetric:
        half = rng.uniform(0.3, 3.0, n)
        lo, hi = -half, half
    else:
        lo = rng.uniform(-3.0, 0.5, n)
        hi = lo + rng.uniform(0.3, 5.0, n)
    lo, hi = np.where(continuous, -np.pi, lo), np.where(continuous, np.pi, hi)
    return lo, hi, continuous


def tool(rng, at, rot_kind=None):
    M = np.eye(4)
    kind = rot_kind or rng.choice(["identity", "axes", "random"])
    if kind == "axes":  # an exact axis permutation with signs
        P = np.eye(3)[rng.permutation(3)] * np.array([sign(rng), sign(rng), 1.0])
        M[:3, :3] = P * np.sign(np.linalg.det(P))
    elif kind == "random":
        M[:3, :3] = rotation(rng)
    M[:3, 3] = at
    return M


def generate(kind, n, rng):
    """(w, p, M, lower, upper, continuous) of one chain of the given kind."""
    w, p = np.zeros((n, 3)), np.zeros((n, 3))
    if kind == "straight":
        # straight at mid-range (symmetric limits, zero = mid): every axis point and the tool on axis 0 (z);
        # axes along z or exactly perpendicular to it; repeated heights are zero-length links
        for i in range(n):
            if i == 0 or rng.random() < 0.4:
                w[i] = Z
            else:
                w[i] = [X, Y, perpendicular(rng, Z)][rng.choice(3, p=[0.25, 0.5, 0.25])]
        if np.all(np.abs(w[:, 2]) == 1.0):  # all axes along z, tool on them: a zero-length chain
            w[1] = Y
        w *= np.array([sign(rng) for _ in range(n)])[:, None]
        h = np.cumsum(np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.05, 0.4, n)))
        p[:, 2] = h
        M = tool(rng, [0.0, 0.0, h[-1] + rng.uniform(0.05, 0.3)])
        lo, hi, cont = limits(rng, n, symmetric=True)
        return w, p, M, lo, hi, cont
    if kind == "all_parallel":
        d = Z if rng.random() < 0.5 else unit(rng)
        for i in range(n):
            w[i] = sign(rng) * d
            p[i] = rng.normal(size=3) * 0.3 if rng.random() < 0.8 else (p[i - 1] if i else 0.0)
    elif kind == "spherical_wrist":
        for i in range(n - 3):
            w[i], p[i] = unit(rng), rng.normal(size=3) * 0.3
        center = rng.normal(size=3) * 0.3
        if rng.random() < 0.5:  # orthogonal wrist z, y, z: the first and last axes coincide at home
            F = rotation(rng)
            wrist = [F[:, 2], F[:, 1], F[:, 2]]
        else:  # three generic directions through one point
            wrist = [unit(rng), unit(rng), unit(rng)]
        for k, i in enumerate(range(n - 3, n)):
            w[i], p[i] = sign(rng) * wrist[k], center
    else:
        w[0], p[0] = unit(rng), rng.normal(size=3) * 0.3
        for i in range(1, n):
            rel = {"coincident": ["coincident", "generic"], "zero_links": ["same_point", "generic"],
                   "mixed": ["generic", "parallel", "perpendicular", "coincident", "same_point", "on_axis"]}[kind]
            r = rng.choice(rel)
            if r == "generic":
                w[i], p[i] = unit(rng), rng.normal(size=3) * 0.3
            elif r == "parallel":
                w[i], p[i] = sign(rng) * w[i - 1], rng.normal(size=3) * 0.3
            elif r == "perpendicular":  # perpendicular and intersecting
                w[i], p[i] = perpendicular(rng, w[i - 1]), p[i - 1] + rng.uniform(-0.3, 0.3) * w[i - 1]
            elif r == "coincident":
                w[i], p[i] = sign(rng) * w[i - 1], p[i - 1] + rng.uniform(-0.3, 0.3) * w[i - 1]
            elif r == "same_point":  # zero-length link, intersecting axes
                w[i], p[i] = unit(rng), p[i - 1]
            else:  # the new axis point lies on the previous axis
                w[i], p[i] = unit(rng), p[i - 1] + rng.uniform(-0.3, 0.3) * w[i - 1]
    tip = p[-1] + (rng.uniform(0.05, 0.3) * w[-1] if rng.random() < 0.3 else rng.normal(size=3) * 0.2)
    M = tool(rng, tip)
    lo, hi, cont = limits(rng, n, symmetric=False)
    return w, p, M, lo, hi, cont


def generic_enough(w):
    """Pairs of axes are exactly parallel or well away from it (1e-3 rad), so the closest-point solves are
    well conditioned and the invariance is defined."""
    s = np.linalg.norm(np.cross(w[:, None, :], w[None, :, :]), axis=-1)
    return bool(np.all((s < 1e-12) | (s > 1e-3)))


def rehomed(w, p, M, q0):
    """The same robot described with its joint zero at q0: screws and tool pose at q0 (product of exponentials)."""
    R, t = np.eye(3), np.zeros(3)
    w2, p2 = np.zeros_like(w), np.zeros_like(p)
    for i in range(len(w)):
        w2[i], p2[i] = R @ w[i], R @ p[i] + t
        Ri = pin.exp3(w[i] * q0[i])
        t, R = R @ (p[i] - Ri @ p[i]) + t, R @ Ri
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = R, t
    return w2, p2, G @ M


def disguise(w, p, M, lo, hi, cont, rng):
    """The same robot: joint zeros shifted on bounded joints (limits shifted along), axes reversed (all, or a
    random subset; limits negated and swapped), axis points slid along their axes, remounted through a random
    rigid transform. Returns the new description and the map q_new = flip * (q - shift)."""
    n = len(w)
    shift = np.where(cont, 0.0, rng.uniform(-2.0, 2.0, n))
    w, p, M = rehomed(w, p, M, shift)
    lo, hi = lo - shift, hi - shift
    flip = -np.ones(n) if rng.random() < 0.5 else np.where(rng.random(n) < 0.5, -1.0, 1.0)
    w = w * flip[:, None]
    lo, hi = np.where(flip < 0, -hi, lo), np.where(flip < 0, -lo, hi)
    p = p + w * rng.uniform(-0.5, 0.5, (n, 1))
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = rotation(rng), rng.uniform(-1.0, 1.0, 3)
    return w @ G[:3, :3].T, p @ G[:3, :3].T + G[:3, 3], G @ M, lo, hi, shift, flip, G


def pinocchio_model(chain, rng):
    """An independent Pinocchio model of the chain: each joint frame at its axis point with a random orientation,
    the axis expressed in it (RevoluteUnaligned), the tool an operational frame on the last joint."""
    model = pin.Model()
    parent, oMp = 0, pin.SE3.Identity()
    for i in range(chain.n):
        oMi = pin.SE3(rotation(rng), chain.p[i].copy())
        axis = oMi.rotation.T @ chain.w[i]
        parent = model.addJoint(parent, pin.JointModelRevoluteUnaligned(axis), oMp.actInv(oMi), f"j{i}")
        oMp = oMi
    fid = model.addFrame(pin.Frame("tool", parent, oMp.actInv(pin.SE3(chain.M)), pin.FrameType.OP_FRAME))
    return model, fid


def pinocchio_fk(model, fid, q):
    data = model.createData()
    out = np.empty((len(q), 4, 4))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        out[k] = data.oMf[fid].homogeneous
    return out


@given(kind=st.sampled_from(KINDS), n=st.integers(6, 9), seed=st.integers(0, 2**63 - 1))
def test_generated_chains_canonical_form_invariant_and_fk_matches_pinocchio(kind, n, seed):
    """Each generated chain and its disguise (zero shifts, axis reversals, slides, a rigid remount) have identical
    canonical parameters (1e-9) and fingerprints; both FKs equal Pinocchio's (1e-10); each canonical form maps back
    onto its own robot; the disguise is the same robot (FK equal through the q map)."""
    rng = np.random.default_rng(seed)
    w, p, M, lo, hi, cont = generate(kind, n, rng)
    assume(generic_enough(w))
    a = Chain(w, p, lo, hi, M, name=kind)
    assume(a.reach > 1e-3)  # every axis on one line with the tool on it (a rare draw) has no canonical scale
    w2, p2, M2, lo2, hi2, shift, flip, G = disguise(a.w, a.p, a.M, lo, hi, cont, rng)
    b = Chain(w2, p2, lo2, hi2, M2, name=kind + " disguised")

    ca, cb = a.canonical(), b.canonical()
    d = np.abs(ca.chain.parameter_vector() - cb.chain.parameter_vector()).max()
    assert d < 1e-9, f"{kind}: canonical parameters differ by {d:.2e}"
    assert ca.fingerprint() == cb.fingerprint()

    q = a.random_q(3, rng)
    qb = flip * (q - shift)
    Ta, Tb = a.fk(q), b.fk(qb)
    assert np.abs(Tb - G @ Ta).max() < 1e-10  # the disguise is the same robot
    for c, qq, T in ((a, q, Ta), (b, qb, Tb)):
        model, fid = pinocchio_model(c, rng)
        assert np.abs(T - pinocchio_fk(model, fid, qq)).max() < 1e-10
    for c, cc, qq, T in ((a, ca, q, Ta), (b, cb, qb, Tb)):
        assert np.abs(cc.to_original_pose(cc.chain.fk(cc.to_canonical_q(qq))) - T).max() < 1e-10
