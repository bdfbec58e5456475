"""Up-axis hypotheses for inputs with no known up (repair_jax.repair.up): the hull faces an
object can rest on, stable ones first, equivariant under any turn."""

from __future__ import annotations

import numpy as np
import pytest

from repair_jax.repair import frame as F
from repair_jax.repair import up as U

Z = np.array([0.0, 0.0, 1.0])


def _pyramid() -> np.ndarray:
    """Corners and edge points of a square pyramid (base 2 x 2 on z = 0, apex at z = 1): its
    base (area 4) is its largest hull face, each side has area sqrt(2)."""
    base = np.array([[1, 1, 0], [1, -1, 0], [-1, -1, 0], [-1, 1, 0]], float)
    apex = np.array([[0.0, 0.0, 1.0]])
    t = np.linspace(0, 1, 7)[:, None, None]
    edges = (base[None] * (1 - t) + apex[None] * t).reshape(-1, 3)
    return np.concatenate([base, apex, edges])


def _leaning_slab() -> np.ndarray:
    """The corners of a slab 20 long in y whose cross-section leans: bottom x in [0, 1] at
    z = 0, top x in [3, 4] at z = 1. Its centroid (x = 2) is over neither the bottom nor the
    top (area 20 each: it tips off both), but over its small ends (area 1, y = 0 and y = 20)
    and its long slanted sides."""
    section = np.array([[0, 0], [1, 0], [4, 1], [3, 1]], float)
    return np.array([[x, y, z] for x, z in section for y in (0.0, 20.0)])


def _rotation(seed: int) -> np.ndarray:
    """A random rotation in float64 (``random_frame``'s tilt, float32, made orthonormal again:
    the maps below are then exact to float64 rounding)."""
    u, _, vt = np.linalg.svd(np.asarray(F.random_frame(seed, so3=True).tilt, np.float64))
    return u @ vt


def _closest(ups, axis) -> tuple[int, float]:
    cos = np.array([u @ axis for u in ups])
    return int(np.argmax(cos)), float(cos.max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_pyramid_stands_on_its_base_first_in_any_turn(seed):
    tilt = _rotation(seed)
    ups = U.hull_ups(_pyramid() @ tilt.T)
    # the first up is the base's inward normal: the true up (an outward normal would give -z)
    np.testing.assert_allclose(ups[0], tilt @ Z, atol=1e-9)
    assert len(ups) == 5  # base and four sides: the edge points merge into them


def test_unstable_faces_come_after_stable_ones_whatever_their_area():
    ups = U.hull_ups(_leaning_slab())
    assert len(ups) == 6
    axes = {"bottom": Z, "top": -Z, "end0": np.array([0.0, 1, 0]), "end1": np.array([0.0, -1, 0])}
    rank = {name: _closest(ups, axis) for name, axis in axes.items()}
    assert all(cos > 1 - 1e-12 for _, cos in rank.values())
    # the slanted sides first (largest, stable), the small stable ends, then bottom and top
    assert {rank["end0"][0], rank["end1"][0]} == {2, 3}
    assert {rank["bottom"][0], rank["top"][0]} == {4, 5}


@pytest.mark.parametrize("seed", [3, 4])
def test_hull_ups_turn_with_the_input(seed):
    # The pyramid's five faces are 45 degrees or more apart, far from the 10-degree merge: the
    # same triangles merge in any turn, so the ups differ by float64 rounding only (a curved
    # object's near-ties in angle or area can merge or rank differently when turned).
    rotation = _rotation(seed)
    before, after = U.hull_ups(_pyramid()), U.hull_ups(_pyramid() @ rotation.T)
    turned = np.stack(before) @ rotation.T
    # as sets (the four sides have one area: their order is rounding's)
    gaps = np.linalg.norm(turned[:, None] - np.stack(after)[None], axis=-1).min(1)
    assert len(before) == len(after) == 5 and gaps.max() < 1e-9


def test_a_flat_cloud_has_no_hull_and_the_principal_axes_fill_in():
    pts = np.random.default_rng(0).normal(size=(100, 3)) * np.array([1.0, 2.0, 0.0])
    assert U.hull_ups(pts) == []
    ups = U.up_axes(pts, "hull")
    assert len(ups) == 6
    np.testing.assert_allclose(np.stack(ups), np.stack(U.pca_ups(pts)), atol=1e-12)


@pytest.mark.parametrize(("up", "count"), [("pca", 6), ("hull", 6), ("hull+pca", 12)])
def test_up_hypotheses_are_a_fixed_number_of_rotations_standing_each_up_on_z(up, count):
    pts = np.random.default_rng(1).normal(size=(300, 3)) * np.array([0.5, 1.0, 2.0])
    ups = U.up_axes(pts, up)
    tilts = F.up_hypotheses(pts, up)
    assert len(ups) == len(tilts) == count
    for u, t in zip(ups, tilts, strict=True):
        np.testing.assert_allclose(t @ t.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(t) == pytest.approx(1.0)
        np.testing.assert_allclose(t @ u, Z, atol=1e-12)


def test_unknown_up_choices_are_refused():
    with pytest.raises(ValueError, match="up must be one of"):
        U.up_axes(_pyramid(), "floor")
    with pytest.raises(ValueError, match="up must be one of"):
        F.canonical_batches(None, [0.0], None, up="floor")


def _box_surface(rng, low, high, count: int) -> np.ndarray:
    """``count`` points on the surface of the box ``[low, high]``, its 8 corners first (the
    hull is then the box exactly)."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    pts = rng.uniform(0, 1, size=(count, 3))
    pts[np.arange(count), rng.integers(0, 3, size=count)] = rng.integers(0, 2, size=count)
    pts[:8] = corners
    return low + pts * (high - low)


def _mug_like(seed: int = 0):
    """Padded parts ``[2, 400, 3]``: a unit box's surface (the body) and a small box's
    [1.8, 2] x [0.4, 0.6] x [0.4, 0.8] far out (the handle), each sampled to the same budget as
    the project's parts are. The samples' mean sits at x = 1.2, off the body's base; the
    surface's, by hull area (body 6, handle 2 x 0.2^2 + 4 x 0.2 x 0.4 = 0.4), at
    x = (6 x 0.5 + 0.4 x 1.9) / 6.4 = 0.59, over it."""
    rng = np.random.default_rng(seed)
    body = _box_surface(rng, [0, 0, 0], [1, 1, 1], 400)
    handle = _box_surface(rng, [1.8, 0.4, 0.4], [2.0, 0.6, 0.8], 400)
    return np.stack([body, handle]), np.ones((2, 400), bool), np.ones(2, bool)


def test_part_weights_weigh_each_part_by_its_surface_not_its_samples():
    points, point_mask, part_mask = _mug_like()
    w = U.part_weights(points, point_mask, part_mask)
    assert w.shape == (800,)
    # each part's hull area (exactly its box's: the corners are samples) over its 400 points
    np.testing.assert_allclose(w[:400], 6.0 / 400, rtol=1e-9)
    np.testing.assert_allclose(w[400:], 0.4 / 400, rtol=1e-9)
    # padding points and padded parts weigh nothing: they are not in the list
    point_mask[1, 200:] = False
    assert U.part_weights(points, point_mask, np.array([True, False])).shape == (400,)
    assert U.part_weights(points, point_mask, part_mask).shape == (600,)


def test_weighted_hull_stands_the_mug_like_object_on_its_base():
    points, point_mask, part_mask = _mug_like()
    cloud = points.reshape(-1, 3)
    weights = U.part_weights(points, point_mask, part_mask)
    base_weighted, cos_w = _closest(U.hull_ups(cloud, weights), Z)
    base_plain, cos_p = _closest(U.hull_ups(cloud), Z)
    assert cos_w > 0.999 and cos_p > 0.999
    # by the samples' mean the base tips over (ranked after every stable face); by the
    # surface's it is stable, and among the six largest
    assert base_weighted < 6 <= base_plain
    with pytest.raises(ValueError, match="weights"):
        U.hull_ups(cloud, weights[:1])


def test_too_few_or_bad_points_are_refused():
    with pytest.raises(ValueError, match="M >= 4"):
        U.up_axes(np.zeros((3, 3)), "hull")
    bad = np.random.default_rng(0).normal(size=(10, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        U.hull_ups(bad)


def test_padding_changes_nothing():
    """Padded parts and padded points (here filled with junk, as no mask promises zeros) are
    neither weighed nor seen: the weights and the up hypotheses equal the unpadded object's."""
    points, point_mask, part_mask = _mug_like()
    padded = np.full((4, 500, 3), 7.0)
    padded[:2, :400] = points
    pm = np.zeros((4, 500), bool)
    pm[:2, :400] = point_mask
    km = np.array([True, True, False, False])
    w = U.part_weights(points, point_mask, part_mask)
    wp = U.part_weights(padded, pm, km)
    np.testing.assert_array_equal(wp, w)
    seen = padded[pm & km[:, None]]
    np.testing.assert_array_equal(seen, points.reshape(-1, 3))
    for up in U.UPS:
        np.testing.assert_array_equal(
            np.stack(U.up_axes(seen, up, wp)), np.stack(U.up_axes(points.reshape(-1, 3), up, w))
        )
