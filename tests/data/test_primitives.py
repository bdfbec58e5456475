"""Mesh primitives and leg helpers of the generators, against closed-form volumes and distances."""

import numpy as np
import pytest

from repair_jax import objects
from repair_jax.data import legs, primitives


def test_box_and_square_strut_volumes():
    box = primitives.box((0, 0, 0), (1.0, 2.0, 3.0))
    assert box.volume == pytest.approx(6.0)
    # A square strut of half-width r along a length L: (2r)^2 L, also when tilted.
    p0, p1 = np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.2, 1.5])
    strut = primitives.strut(p0, p1, 0.05, 0.05, sides=4, ref=(0, 0, 1.0))
    assert strut.volume == pytest.approx(0.1**2 * np.linalg.norm(p1 - p0))
    assert objects.mesh_problems(strut) == []


def test_tapered_round_strut_is_a_frustum_of_its_polygon():
    # A regular n-gon of circumradius r has area n r^2 sin(2 pi / n) / 2; a frustum of similar
    # sections has volume h (A0 + A1 + sqrt(A0 A1)) / 3.
    n, r0, r1, h = 12, 0.2, 0.1, 2.0
    strut = primitives.strut((0, 0, 0), (0, 0, h), r0, r1, sides=n)
    area = [n * r**2 * np.sin(2 * np.pi / n) / 2 for r in (r0, r1)]
    assert strut.volume == pytest.approx(h * (area[0] + area[1] + np.sqrt(area[0] * area[1])) / 3)


def test_slab_volume_with_and_without_bevel():
    def rect(inset):
        return primitives.outline("rrect", 0.5 - inset, 0.25 - inset)

    assert primitives.slab(rect, 0.0, 0.1).volume == pytest.approx(1.0 * 0.5 * 0.1)
    # A bevel b over the top b of height: a frustum of rectangles (1 x 0.5) -> (1-2b x 0.5-2b).
    b = 0.02
    a0, a1 = 1.0 * 0.5, (1 - 2 * b) * (0.5 - 2 * b)
    expected = 1.0 * 0.5 * (0.1 - b) + b * (a0 + a1 + np.sqrt(a0 * a1)) / 3
    assert primitives.slab(rect, 0.0, 0.1, b).volume == pytest.approx(expected, rel=1e-3)


def test_sample_segment_and_clearance():
    seg = primitives.sample_segment((0, 0, 0), (0, 0, 1.0), k=5)
    np.testing.assert_allclose(seg[:, 2], [0, 0.25, 0.5, 0.75, 1.0])
    other = primitives.sample_segment((0.3, 0, 0), (0.3, 0, 1.0))
    # Parallel axes 0.3 apart, radii 0.1 and 0.05: gap 0.15.
    assert primitives.clearance(seg, 0.1, [(other, 0.05)]) == pytest.approx(0.15)
    assert primitives.clearance(seg, 0.1, []) == np.inf


def test_union_of_overlapping_boxes_is_one_clean_solid():
    a = primitives.box((0, 0, 0), (1.0, 1.0, 1.0))
    b = primitives.box((0.5, 0.5, 0.5), (1.5, 1.5, 1.5))
    out = primitives.union([a, b])
    assert objects.mesh_problems(out) == []
    assert out.volume == pytest.approx(2.0 - 0.125)


@pytest.mark.parametrize("kind", ["rrect", "ellipse"])
def test_leg_layout_stays_inside_the_footprint(kind):
    fp = legs.Footprint(kind, 0.3, 0.2, 0.05 if kind == "rrect" else 0.0)
    for n in (3, 4, 5, 6):
        pos = legs.leg_layout(np.random.default_rng(n), fp, n, inset=0.02, margin=0.03)
        assert pos.shape == (n, 2)
        assert np.all(fp.contains(pos, 0.03))
        angles = np.arctan2(pos[:, 1], pos[:, 0])
        assert np.all(np.diff(angles) > 0)  # sorted by angle


def test_footprint_contains_against_distances():
    fp = legs.Footprint("rrect", 0.3, 0.2)
    # (0.25, 0) is 0.05 inside the right edge, (0, 0.19) 0.01 inside the top edge.
    assert fp.contains(np.array([0.25, 0.0]), 0.049) and not fp.contains(np.array([0.25, 0]), 0.051)
    assert fp.contains(np.array([0.0, 0.19]), 0.009) and not fp.contains(np.array([0, 0.19]), 0.011)
    circle = legs.Footprint("ellipse", 0.2, 0.2)
    assert circle.contains(np.array([0.1, 0.0]), 0.099) and not circle.contains(
        np.array([0.1, 0.0]), 0.101
    )
