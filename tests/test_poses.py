"""`morphik.robot.poses.as_poses`, the one target validator: every accepted form, every rejected one, and Chain using it."""
import numpy as np
import pinocchio as pin
import pytest

from morphik import Chain, InvalidTarget, MorphikError
from morphik.robot.poses import as_poses


def rigid(k=3, seed=0):
    """k rigid transforms (exponentials of random twists)."""
    return np.stack([pin.exp6(pin.Motion(np.random.default_rng(seed + i).normal(size=6))).homogeneous for i in range(k)])


def test_accepted_forms():
    """A pinocchio.SE3, a list or tuple of them, a (4,4) and a (B,4,4) array all give (B,4,4) float64."""
    T = rigid(3)
    se3 = [pin.SE3(t) for t in T]
    for given, want in ((se3[0], T[:1]), (se3, T), (tuple(se3), T), (T[0], T[:1]), (T, T), (T.tolist(), T),
                        (T.astype(np.float32), T.astype(np.float32).astype(np.float64))):
        out = as_poses(given)
        assert out.dtype == np.float64 and out.shape == want.shape and out.flags.c_contiguous
        np.testing.assert_allclose(out, want, atol=1e-15)


def test_input_is_not_modified():
    T = rigid(2)
    before = T.copy()
    as_poses(T)
    np.testing.assert_array_equal(T, before)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((3, 3)), "shape"),
    (np.zeros((2, 3, 4)), "shape"),
    (np.zeros((2, 2, 4, 4)), "shape"),
    (np.zeros((0, 4, 4)), "empty"),
    ([], "shape|empty"),
    ("pose", "must be"),
    ([[1, 2], [3]], "must be"),
])
def test_wrong_shapes_and_types(bad, match):
    with pytest.raises(InvalidTarget, match=match):
        as_poses(bad)


def test_nan_and_inf_name_the_targets():
    T = rigid(4)
    T[1, 0, 3] = np.nan
    T[3, 2, 2] = np.inf
    with pytest.raises(InvalidTarget, match=r"targets \[1, 3\] contain NaN or inf"):
        as_poses(T)


def test_bottom_row_must_be_0001():
    """A bottom row of [0 0 0 2] (accepted and 'converged' 0.33 m off before) or with a nonzero entry is rejected."""
    for row in ([0, 0, 0, 2], [0, 0.1, 0, 1], [0, 0, 0, 0], [1e-6, 0, 0, 1]):
        T = rigid(3)
        T[2, 3] = row
        with pytest.raises(InvalidTarget, match=r"targets \[2\] have a bottom row other than \[0, 0, 0, 1\]"):
            as_poses(T)
    T = rigid(1)[0]
    T[3, 3] = 1 + 1e-13  # round-off is fine
    as_poses(T)


def test_rotation_block_must_be_a_rotation():
    """Scaled, sheared and reflected 3x3 blocks are rejected."""
    for M in (2 * np.eye(3), np.array([[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]), np.diag([1.0, 1.0, -1.0])):
        T = rigid(2)
        T[0, :3, :3] = M
        with pytest.raises(InvalidTarget, match=r"targets \[0\] have a 3x3 block that is not a rotation"):
            as_poses(T)


def test_compiled_check_flags_everything_the_numpy_check_rejects():
    """`_core.pose_defects` (the fast path) flags every pose the NumPy checks reject, with the same category,
    on poses perturbed around both tolerances; valid ones pass both."""
    from morphik import _core
    from morphik.robot import poses

    rng = np.random.default_rng(3)
    T = np.repeat(rigid(1), 400, axis=0)
    kind = rng.integers(0, 4, 400)
    size = 10.0 ** rng.uniform(-11, -4, 400)
    for i in range(400):
        if kind[i] == 1:
            T[i, rng.integers(0, 4), rng.integers(0, 4)] = [np.nan, np.inf, -np.inf][i % 3]
        elif kind[i] == 2:
            T[i, 3, rng.integers(0, 4)] += size[i] * rng.choice([-1, 1])
        elif kind[i] == 3:
            T[i, rng.integers(0, 3), rng.integers(0, 3)] += size[i] * rng.choice([-1, 1])
    codes = _core.pose_defects(T, poses.ROTATION_TOLERANCE, poses.BOTTOM_ROW_TOLERANCE)
    rejected = {1: "NaN or inf", 2: "bottom row", 3: "not a rotation"}
    n_bad = 0
    for i in range(400):
        try:
            poses._numpy_checks(T[i:i + 1], "targets")
        except InvalidTarget as e:
            n_bad += 1
            assert rejected[int(codes[i])] in str(e), (i, codes[i], str(e))
        else:
            assert codes[i] == 0, (i, codes[i])
    assert 100 < n_bad < 350  # both sides of the tolerances are exercised


def test_messages_are_one_line_and_errors_are_value_errors():
    T = rigid(30)
    T[:, 3, 3] = 2
    with pytest.raises(InvalidTarget) as exc:
        as_poses(T)
    assert "\n" not in str(exc.value) and "(and 20 more)" in str(exc.value)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, MorphikError)


def test_allow_empty_for_batch_operations():
    assert as_poses(np.zeros((0, 4, 4)), allow_empty=True).shape == (0, 4, 4)


def test_chain_uses_the_validator():
    """Chain.polish, pose_error and the canonical pose maps reject a bad bottom row with InvalidTarget."""
    chain = Chain(np.tile([0.0, 0.0, 1.0], (6, 1)), np.outer(np.arange(6), [0.1, 0, 0]), -np.ones(6), np.ones(6),
                  np.eye(4))
    T = chain.fk(np.zeros((1, 6)))
    bad = T.copy()
    bad[0, 3, 3] = 2.0
    q = np.zeros((1, 6))
    cc = chain.canonical()
    for call in (lambda x: chain.polish(q, x), lambda x: chain.pose_error(q, x),
                 lambda x: cc.to_canonical_pose(x), lambda x: cc.to_original_pose(x)):
        call(T)
        with pytest.raises(InvalidTarget, match="bottom row"):
            call(bad)
    assert chain.polish(np.zeros((0, 6)), np.zeros((0, 4, 4))).q.shape == (0, 6)  # an empty batch is a batch
    import morphik.robot.chain

    assert not hasattr(morphik.robot.chain, "_as_poses")  # one validator


def test_quaternion_matrix_matches_pinocchio_in_both_orders():
    """The one quaternion -> matrix map agrees with Pinocchio's (Eigen) for (w,x,y,z) and (x,y,z,w) input."""
    import pinocchio as pin

    from morphik.robot.poses import quaternion_matrix

    rng = np.random.default_rng(0)
    for _ in range(20):
        x, y, z, w = rng.normal(size=4)
        R = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        np.testing.assert_allclose(quaternion_matrix([w, x, y, z], scalar_first=True), R, atol=1e-12)
        np.testing.assert_allclose(quaternion_matrix([x, y, z, w], scalar_first=False), R, atol=1e-12)
    batch = rng.normal(size=(5, 4))
    assert quaternion_matrix(batch).shape == (5, 3, 3)
