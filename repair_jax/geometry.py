"""Rigid-body geometry: quaternions, rotation matrices, the 6D representation, poses.

Conventions (used everywhere in repair-jax):

* A quaternion is ``(w, x, y, z)`` with the scalar first; the identity is ``(1, 0, 0, 0)``.
  ``q`` and ``-q`` are the same rotation.
* A pose is ``(translation [..., 3], quaternion [..., 4])`` and acts on points as
  ``apply_pose(p, t, q) = R(q) @ p + t`` (rotate about the origin, then translate).
  It prints as ``(tx, ty, tz, w, x, y, z)``.
* Points are row vectors in arrays ``[..., N, 3]``; ``rotate_points`` computes ``p @ R.T``.

Every function is pure, jittable and batched by broadcasting over leading dimensions. The array
functions are ``jax.jit``-ed: called eagerly (frames, refinement, metrics on the host side) each
is one compiled program per input shape instead of one per primitive; inside a jitted caller
XLA inlines them, so the caller's program is the one it was.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_EPS = 1e-12

# The identity rotation: as a quaternion (w, x, y, z), and in the 6D representation (the first
# two columns of the identity matrix, :func:`matrix_to_rotation_6d`). Heads initialise to them.
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


@jax.jit
def quat_normalize(q: jax.Array, eps: float = _EPS) -> jax.Array:
    """Unit quaternion. ``q: [..., 4]`` -> ``[..., 4]``; a zero quaternion gives the identity."""
    norm_sq = jnp.sum(q * q, axis=-1, keepdims=True)
    identity = jnp.zeros_like(q).at[..., 0].set(1.0)
    safe = norm_sq > eps
    # Clean the input before the sqrt so that a zero vector does not send NaN through grad.
    q_safe = jnp.where(safe, q, identity)
    return jnp.where(safe, q_safe * jax.lax.rsqrt(jnp.where(safe, norm_sq, 1.0)), identity)


@jax.jit
def quat_multiply(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``). ``[..., 4]`` each."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


@jax.jit
def quat_conjugate(q: jax.Array) -> jax.Array:
    """Conjugate ``(w, -x, -y, -z)``; the inverse rotation of a unit quaternion. ``[..., 4]``."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


@jax.jit
def quat_to_matrix(q: jax.Array) -> jax.Array:
    """Rotation matrix of a quaternion (normalised first). ``q: [..., 4]`` -> ``[..., 3, 3]``."""
    w, x, y, z = jnp.moveaxis(quat_normalize(q), -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


@jax.jit
def matrix_to_quat(m: jax.Array) -> jax.Array:
    """Unit quaternion (``w >= 0``) of a rotation matrix. ``m: [..., 3, 3]`` -> ``[..., 4]``.

    Shepperd's method: of the four candidate formulas the one with the largest pivot is
    taken, so the result is accurate for every rotation (including 180 degrees).
    """
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    # Candidate k uses 4 * q_k^2 = pivot_k as its pivot.
    pivots = jnp.stack(
        [1 + trace, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1
    )
    d = lambda i, j: m[..., i, j] - m[..., j, i]  # noqa: E731
    s = lambda i, j: m[..., i, j] + m[..., j, i]  # noqa: E731
    cands = jnp.stack(
        [
            jnp.stack([pivots[..., 0], d(2, 1), d(0, 2), d(1, 0)], axis=-1),
            jnp.stack([d(2, 1), pivots[..., 1], s(0, 1), s(0, 2)], axis=-1),
            jnp.stack([d(0, 2), s(0, 1), pivots[..., 2], s(1, 2)], axis=-1),
            jnp.stack([d(1, 0), s(0, 2), s(1, 2), pivots[..., 3]], axis=-1),
        ],
        axis=-2,
    )  # [..., 4 candidates, 4]
    best = jnp.argmax(pivots, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return jnp.where(q[..., :1] < 0, -q, q)


@jax.jit
def rotate_points(points: jax.Array, q: jax.Array) -> jax.Array:
    """Rotate points by a quaternion.

    ``points: [..., N, 3]``, ``q: [..., 4]`` -> ``[..., N, 3]``.
    """
    r = quat_to_matrix(q)
    return jnp.einsum("...nj,...ij->...ni", points, r)


@jax.jit
def apply_pose(points: jax.Array, translation: jax.Array, quaternion: jax.Array) -> jax.Array:
    """``R(q) p + t`` for every point.

    Args:
      points: ``[..., N, 3]``.
      translation: ``[..., 3]``.
      quaternion: ``[..., 4]`` ``(w, x, y, z)``, normalised inside.

    Returns:
      ``[..., N, 3]``.
    """
    return rotate_points(points, quaternion) + translation[..., None, :]


@jax.jit
def apply_pose_about(
    points: jax.Array, center: jax.Array, translation: jax.Array, quaternion: jax.Array
) -> jax.Array:
    """A pose about a centre: ``R(q) (p - c) + c + t``, the convention of part poses.

    With this convention the identity pose means "leave the part where it is" wherever the part
    sits, and ``t`` is the displacement of the part's centre.

    Args:
      points: ``[..., N, 3]``.
      center: ``[..., 3]``.
      translation: ``[..., 3]``.
      quaternion: ``[..., 4]``.

    Returns:
      ``[..., N, 3]``.
    """
    c = center[..., None, :]
    return rotate_points(points - c, quaternion) + c + translation[..., None, :]


@jax.jit
def kabsch(
    source: jax.Array, target: jax.Array, mask: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """Least-squares rigid pose mapping ``source`` onto ``target`` about the source centroid.

    Returns ``(translation [..., 3], quaternion [..., 4])`` such that
    ``apply_pose_about(source, centroid(source), t, q)`` best matches ``target`` point for point
    (Kabsch / Umeyama without scale). Used to read the true pose of a segment off known
    correspondences.

    Args:
      source: ``[..., N, 3]``.
      target: ``[..., N, 3]``, row ``i`` corresponds to row ``i`` of ``source``.
      mask: ``[..., N]`` bool, True for real points; ``None`` for all.
    """
    if mask is None:
        mask = jnp.ones(source.shape[:-1], bool)
    w = mask.astype(source.dtype)[..., None]
    count = jnp.maximum(jnp.sum(w, axis=-2), 1.0)
    cs = jnp.sum(source * w, axis=-2) / count
    ct = jnp.sum(target * w, axis=-2) / count
    a = (source - cs[..., None, :]) * w
    b = (target - ct[..., None, :]) * w
    h = jnp.einsum("...ni,...nj->...ij", a, b)
    u, _, vt = jnp.linalg.svd(h)
    d = jnp.sign(jnp.linalg.det(jnp.einsum("...ij,...jk->...ik", u, vt)))
    d = jnp.where(d == 0, 1.0, d)
    diag = jnp.stack([jnp.ones_like(d), jnp.ones_like(d), d], axis=-1)
    r = jnp.einsum("...ji,...j,...kj->...ik", vt, diag, u)
    return ct - cs, matrix_to_quat(r)


def random_quaternion(key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """Rotations uniform on SO(3) (Haar measure), as unit quaternions with ``w >= 0``.

    A standard normal 4-vector, normalised, is uniform on S^3, and S^3 covers SO(3) twice
    with equal measure. Returns ``[*shape, 4]``.
    """
    q = quat_normalize(jax.random.normal(key, (*shape, 4)))
    return jnp.where(q[..., :1] < 0, -q, q)


@jax.jit
def quat_angle(q1: jax.Array, q2: jax.Array) -> jax.Array:
    """Geodesic angle in radians, in ``[0, pi]``, between two rotations. ``[..., 4]`` -> ``[...]``.

    ``q`` and ``-q`` give the same angle. Computed as ``2 atan2(|v|, |w|)`` of the relative
    rotation, which is accurate near 0 and pi (``arccos`` is not).
    """
    rel = quat_multiply(quat_conjugate(quat_normalize(q1)), quat_normalize(q2))
    v_norm = jnp.sqrt(jnp.sum(rel[..., 1:] ** 2, axis=-1) + 1e-30)
    return 2.0 * jnp.arctan2(v_norm, jnp.abs(rel[..., 0]))


@jax.jit
def symmetric_quat_angle(q_pred: jax.Array, q_true: jax.Array, symmetries: jax.Array) -> jax.Array:
    """Smallest geodesic angle between ``q_pred`` and ``q_true * s`` over a symmetry group.

    Args:
      q_pred: ``[..., 4]``.
      q_true: ``[..., 4]``.
      symmetries: ``[S, 4]`` quaternions of the object's self-symmetries (with the identity),
        acting in the object's own frame.

    Returns:
      ``[...]`` angles in radians.
    """
    candidates = quat_multiply(q_true[..., None, :], symmetries)  # [..., S, 4]
    return jnp.min(quat_angle(q_pred[..., None, :], candidates), axis=-1)


def box_symmetries() -> jax.Array:
    """The rotations that map a box with three distinct extents onto itself (Klein group).

    Identity and the half-turns about x, y and z: ``[4, 4]``.
    """
    return jnp.array(
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


@jax.jit
def rotation_6d_to_matrix(d6: jax.Array) -> jax.Array:
    """Continuous 6D representation (Zhou et al., CVPR 2019) to a rotation matrix.

    The two 3-vectors ``a1 = d6[..., :3]`` and ``a2 = d6[..., 3:]`` are orthonormalised by
    Gram-Schmidt into the first two *columns* of the matrix; the third is their cross product.
    ``d6: [..., 6]`` -> ``[..., 3, 3]``.
    """
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / jnp.sqrt(jnp.sum(a1 * a1, axis=-1, keepdims=True) + _EPS)
    a2 = a2 - jnp.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / jnp.sqrt(jnp.sum(a2 * a2, axis=-1, keepdims=True) + _EPS)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=-1)


@jax.jit
def matrix_to_rotation_6d(m: jax.Array) -> jax.Array:
    """The first two columns of a rotation matrix. ``[..., 3, 3]`` -> ``[..., 6]``."""
    return jnp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


@jax.jit
def rotation_6d_to_quat(d6: jax.Array) -> jax.Array:
    """6D representation to a unit quaternion. ``[..., 6]`` -> ``[..., 4]``."""
    return matrix_to_quat(rotation_6d_to_matrix(d6))


def format_pose(translation, quaternion) -> str:
    """``"(tx, ty, tz, w, x, y, z)"`` with 4 decimals, for logs and reports."""
    values = [float(v) for v in translation] + [float(v) for v in quaternion]
    return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"
