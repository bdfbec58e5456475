"""Quaternion algebra against rotation matrices, the 6D representation, poses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry as g


def _axis_angle_matrix(axis, angle):
    """Rodrigues' formula in numpy: an independent reference."""
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _axis_angle_quat(axis, angle):
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


@pytest.fixture(scope="module")
def quats():
    return g.random_quaternion(jax.random.key(0), (64,))


def test_identity_is_w_first():
    np.testing.assert_allclose(g.quat_to_matrix(jnp.array([1.0, 0, 0, 0])), np.eye(3), atol=1e-7)


@pytest.mark.parametrize(
    "axis,angle", [([1, 0, 0], 0.3), ([0, 1, 0], -1.2), ([1, 2, 3], 2.5), ([0, 0, 1], np.pi)]
)
def test_quat_to_matrix_matches_rodrigues(axis, angle):
    q = jnp.asarray(_axis_angle_quat(axis, angle), jnp.float32)
    np.testing.assert_allclose(g.quat_to_matrix(q), _axis_angle_matrix(axis, angle), atol=1e-6)


def test_matrices_are_rotations(quats):
    r = np.asarray(g.quat_to_matrix(quats), np.float64)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-5)


def test_q_and_minus_q_are_the_same_rotation(quats):
    np.testing.assert_allclose(g.quat_to_matrix(quats), g.quat_to_matrix(-quats), atol=1e-6)
    np.testing.assert_allclose(g.quat_angle(quats, -quats), 0.0, atol=1e-3)


def test_multiply_composes_like_matrices(quats):
    a, b = quats[:32], quats[32:]
    lhs = g.quat_to_matrix(g.quat_multiply(a, b))
    rhs = g.quat_to_matrix(a) @ g.quat_to_matrix(b)
    np.testing.assert_allclose(lhs, rhs, atol=1e-5)


def test_conjugate_is_inverse(quats):
    prod = g.quat_multiply(quats, g.quat_conjugate(quats))
    np.testing.assert_allclose(prod, np.tile([1.0, 0, 0, 0], (64, 1)), atol=1e-6)


def test_rotate_points_is_matrix_product(quats):
    pts = jax.random.normal(jax.random.key(1), (64, 10, 3))
    expected = np.einsum("bij,bnj->bni", g.quat_to_matrix(quats), pts)
    np.testing.assert_allclose(g.rotate_points(pts, quats), expected, atol=1e-5)


def test_matrix_to_quat_roundtrip_including_half_turns(quats):
    half_turns = jnp.asarray(
        [_axis_angle_quat(a, np.pi) for a in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0])],
        jnp.float32,
    )
    qs = jnp.concatenate([quats, half_turns])
    back = g.matrix_to_quat(g.quat_to_matrix(qs))
    np.testing.assert_allclose(g.quat_angle(qs, back), 0.0, atol=2e-3)
    assert np.all(np.asarray(back[:, 0]) >= 0)


def test_normalize_handles_zero_without_nan():
    q = g.quat_normalize(jnp.zeros(4))
    np.testing.assert_allclose(q, [1.0, 0, 0, 0])
    grad = jax.grad(lambda v: g.quat_normalize(v)[0])(jnp.zeros(4))
    assert np.all(np.isfinite(grad))


def test_angle_matches_construction():
    for angle in [0.0, 0.1, 1.0, 2.0, 3.1]:
        q = jnp.asarray(_axis_angle_quat([1, -1, 2], angle), jnp.float32)
        assert abs(float(g.quat_angle(jnp.array([1.0, 0, 0, 0]), q)) - angle) < 1e-4


def test_random_quaternion_is_uniform():
    # Under the Haar measure the rotation angle has density (1 - cos t) / pi, mean pi/2 + 2/pi.
    q = g.random_quaternion(jax.random.key(2), (20000,))
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    angles = np.asarray(g.quat_angle(jnp.array([1.0, 0, 0, 0]), q))
    assert abs(angles.mean() - (np.pi / 2 + 2 / np.pi)) < 0.02
    # The rotated z axis is uniform on the sphere: each coordinate has mean 0, variance 1/3.
    z = np.asarray(g.rotate_points(jnp.array([[0.0, 0, 1]]), q))[:, 0]
    np.testing.assert_allclose(z.mean(0), 0.0, atol=0.02)
    np.testing.assert_allclose(z.var(0), 1 / 3, atol=0.02)


def test_apply_pose_rotates_then_translates(quats):
    pts = jax.random.normal(jax.random.key(3), (5, 3))
    t = jnp.array([0.1, -0.2, 0.3])
    out = g.apply_pose(pts, t, quats[0])
    np.testing.assert_allclose(out, pts @ g.quat_to_matrix(quats[0]).T + t, atol=1e-5)
    np.testing.assert_allclose(g.apply_pose(pts, jnp.zeros(3), jnp.array([1.0, 0, 0, 0])), pts)


def test_6d_roundtrip_and_orthonormal(quats):
    r = g.quat_to_matrix(quats)
    np.testing.assert_allclose(g.rotation_6d_to_matrix(g.matrix_to_rotation_6d(r)), r, atol=1e-5)
    raw = jax.random.normal(jax.random.key(4), (64, 6))
    m = np.asarray(g.rotation_6d_to_matrix(raw), np.float64)
    np.testing.assert_allclose(
        m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-5)
    np.testing.assert_allclose(
        g.quat_angle(g.rotation_6d_to_quat(g.matrix_to_rotation_6d(r)), quats), 0.0, atol=2e-3
    )


def test_symmetric_angle_ignores_box_symmetries(quats):
    sym = g.box_symmetries()
    for s in sym:
        q = g.quat_multiply(quats, jnp.broadcast_to(s, quats.shape))
        np.testing.assert_allclose(g.symmetric_quat_angle(q, quats, sym), 0.0, atol=2e-3)
    # A quarter turn about z is not a symmetry of a box with distinct extents.
    quarter = jnp.asarray(_axis_angle_quat([0, 0, 1], np.pi / 2), jnp.float32)
    angle = g.symmetric_quat_angle(g.quat_multiply(quats, quarter), quats, sym)
    np.testing.assert_allclose(angle, np.pi / 2, atol=2e-3)


def test_jit_equals_no_jit(quats):
    # The functions are jitted themselves: the reference runs them op by op.
    pts = jax.random.normal(jax.random.key(5), (64, 7, 3))
    t = jnp.ones((64, 3))
    with jax.disable_jit():
        eager_pose = g.apply_pose(pts, t, quats)
        eager_quat = g.matrix_to_quat(g.quat_to_matrix(quats))
    np.testing.assert_allclose(g.apply_pose(pts, t, quats), eager_pose, atol=1e-6)
    np.testing.assert_allclose(g.matrix_to_quat(g.quat_to_matrix(quats)), eager_quat, atol=1e-6)


def test_format_pose():
    assert g.format_pose([0, 0, 0], [1, 0, 0, 0]) == (
        "(0.0000, 0.0000, 0.0000, 1.0000, 0.0000, 0.0000, 0.0000)"
    )


def test_apply_pose_about_keeps_centre_under_rotation(quats):
    pts = jax.random.normal(jax.random.key(6), (64, 9, 3)) + 5.0
    c = pts.mean(axis=1)
    out = g.apply_pose_about(pts, c, jnp.zeros((64, 3)), quats)
    np.testing.assert_allclose(out.mean(axis=1), c, atol=1e-4)
    np.testing.assert_allclose(
        g.apply_pose_about(
            pts, c, jnp.zeros((64, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (64, 1))
        ),
        pts,
        atol=1e-6,
    )


def test_kabsch_recovers_pose_and_ignores_padding(quats):
    src = jax.random.normal(jax.random.key(7), (64, 20, 3))
    t = jax.random.normal(jax.random.key(8), (64, 3))
    dst = g.apply_pose_about(src, src.mean(axis=1), t, quats)
    t_est, q_est = g.kabsch(src, dst)
    np.testing.assert_allclose(t_est, t, atol=1e-4)
    np.testing.assert_allclose(g.quat_angle(q_est, quats), 0.0, atol=3e-3)
    # Padding rows with garbage and masking them out gives the same pose.
    garbage = jax.random.normal(jax.random.key(9), (64, 5, 3)) * 100
    mask = jnp.concatenate([jnp.ones((64, 20), bool), jnp.zeros((64, 5), bool)], axis=1)
    t_pad, q_pad = g.kabsch(
        jnp.concatenate([src, garbage], 1), jnp.concatenate([dst, -garbage], 1), mask
    )
    np.testing.assert_allclose(t_pad, t, atol=1e-4)
    np.testing.assert_allclose(g.quat_angle(q_pad, quats), 0.0, atol=3e-3)


def test_identity_constants_are_the_identity_rotation():
    # The one definition the pose heads initialise to (nn.pointnet, nn.part_graph).
    from repair_jax.nn.pointnet import HYPOTHESIS_ROTATIONS, _quat_to_6d

    eye = np.eye(3, dtype=np.float32)
    np.testing.assert_array_equal(g.quat_to_matrix(jnp.asarray(g.IDENTITY_QUAT)), eye)
    np.testing.assert_array_equal(g.rotation_6d_to_matrix(jnp.asarray(g.IDENTITY_6D)), eye)
    np.testing.assert_array_equal(g.matrix_to_rotation_6d(jnp.asarray(eye)), g.IDENTITY_6D)
    assert _quat_to_6d(g.IDENTITY_QUAT) == g.IDENTITY_6D
    assert HYPOTHESIS_ROTATIONS[0] == g.IDENTITY_QUAT
