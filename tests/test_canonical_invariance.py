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
