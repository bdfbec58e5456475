"""The handle facing prior (repair_jax.repair.facing.handle_sides, facing_prior_penalty(...,
"handle"); predict_any_frame(facing_prior="handle")): a mug's handle, read off its segments,
rules out the yaw hypotheses that turn every segment off the body away from +x."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from repair_jax import repair
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import facing
from repair_jax.repair import frame as F

N = 64  # points per part slot


def _cylinder(rng, radius, z0, z1, n=N):
    a = 2 * np.pi * (np.arange(n) + rng.uniform()) / n  # even round the axis: centred on it
    return np.stack([radius * np.cos(a), radius * np.sin(a), rng.uniform(z0, z1, n)], -1)


def _handle(rng, azimuth_deg, n=N):
    """An arc from the body's wall (radius 0.4) out to 0.7 and back, at ``azimuth_deg``."""
    t = rng.uniform(0.0, np.pi, n)
    r, z = 0.4 + 0.3 * np.sin(t), 0.5 + 0.3 * np.cos(t)
    a = np.radians(azimuth_deg)
    return np.stack([r * np.cos(a), r * np.sin(a), z], -1)


def _object(parts, slots=4):
    """``(points [1, P, N, 3], point_mask, part_mask)`` of the parts, padded to ``slots``."""
    points = np.zeros((1, slots, N, 3))
    point_mask = np.zeros((1, slots, N), bool)
    part_mask = np.zeros((1, slots), bool)
    for i, p in enumerate(parts):
        points[0, i, : len(p)], point_mask[0, i, : len(p)], part_mask[0, i] = p, True, True
    return points, point_mask, part_mask


def _turned(obj, yaw, scale=1.0, offset=(0.0, 0.0, 0.0)):
    points, point_mask, part_mask = obj
    moved = points @ F.yaw_matrix(yaw).T * scale + np.asarray(offset)
    return moved, point_mask, part_mask


@pytest.fixture(scope="module")
def mug():
    rng = np.random.default_rng(0)
    # The handle in slot 0 and the body in slot 1: the body is found by its spread, not its slot.
    return _object([_handle(rng, 0.0), _cylinder(rng, 0.4, 0.0, 1.0)])


def test_the_handle_is_off_the_body_along_plus_x(mug):
    angle, offset = facing.handle_sides(*mug)
    assert offset[0, 1] == 0.0 and offset[0, 2:].tolist() == [0.0, 0.0]  # body and padding
    assert angle[0, 1:].tolist() == [0.0, 0.0, 0.0]
    assert abs(angle[0, 0]) < 1.0, angle
    # The arc's mean radius is 0.4 + 0.3 * 2 / pi (t uniform on [0, pi]); the wall's RMS radius
    # is 0.4 exactly.
    assert offset[0, 0] == pytest.approx((0.4 + 0.6 / np.pi) / 0.4, rel=0.05)
    assert offset[0, 0] > facing.HANDLE_MIN_OFFSET


@pytest.mark.parametrize("yaw", [0.4, np.pi / 2, -2.5, np.pi])
def test_handle_sides_turn_with_the_object_and_ignore_scale_and_offset(mug, yaw):
    angle0, offset0 = facing.handle_sides(*mug)
    angle, offset = facing.handle_sides(*_turned(mug, yaw, 3.0, (5.0, -2.0, 1.0)))
    gap = (angle[0, 0] - angle0[0, 0] - np.degrees(yaw) + 180.0) % 360.0 - 180.0
    assert abs(gap) < 1e-6, (angle, angle0)
    np.testing.assert_allclose(offset, offset0, atol=1e-9)


def test_handle_sides_ignore_padding(mug):
    """Garbage under the masks (NaN and far points in padded slots and points) changes
    nothing."""
    points, point_mask, part_mask = mug
    junk = np.where(point_mask[..., None] & part_mask[..., None, None], points, np.nan)
    junk[0, 3] = 50.0
    point_mask = point_mask.copy()
    point_mask[0, 3] = True  # a padded slot whose points are marked real
    got = facing.handle_sides(junk, point_mask, part_mask)
    want = facing.handle_sides(*mug)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    # Padded to 2 slots (no padding) or 4: the same sides on the real slots.
    tight = tuple(x[:, :2] for x in mug)
    for a, b in zip(facing.handle_sides(*tight), want, strict=True):
        np.testing.assert_array_equal(a, b[:, :2])


def _penalty(obj, yaws):
    batch = [_turned(obj, y) for y in yaws]
    points, point_mask, part_mask = (np.concatenate([b[k] for b in batch]) for k in range(3))
    stacked = SimpleNamespace(points=points, point_mask=point_mask, part_mask=part_mask)
    return facing.facing_prior_penalty(stacked, "handle")


def test_the_penalty_keeps_a_handle_near_plus_x_and_rules_out_one_far_from_it(mug):
    near = np.radians([0.0, 30.0, -40.0])
    far = np.radians([60.0, -90.0, 180.0])
    np.testing.assert_array_equal(_penalty(mug, near), 0.0)
    np.testing.assert_array_equal(_penalty(mug, far), facing.PRIOR_PENALTY)


def test_any_handle_near_plus_x_keeps_a_hypothesis(mug):
    """A mug with a second handle a half turn round: either handle at +x is kept, a quarter
    turn between them is not."""
    rng = np.random.default_rng(1)
    two = _object([_cylinder(rng, 0.4, 0.0, 1.0), _handle(rng, 0.0), _handle(rng, 180.0)])
    np.testing.assert_array_equal(_penalty(two, [0.0, np.pi]), 0.0)
    np.testing.assert_array_equal(_penalty(two, [np.pi / 2, -np.pi / 2]), facing.PRIOR_PENALTY)


def test_nothing_off_the_body_rules_nothing_out():
    """A cup without a handle: a body and a bottom centred on it (and a body alone) give no
    side, so no hypothesis is ruled out at any turn."""
    rng = np.random.default_rng(2)
    a = rng.uniform(0.0, 2 * np.pi, N)
    r = 0.38 * np.sqrt(rng.uniform(0.0, 1.0, N))
    bottom = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(N)], -1)
    cup = _object([_cylinder(rng, 0.4, 0.0, 1.0), bottom])
    assert facing.handle_sides(*cup)[1].max() < facing.HANDLE_MIN_OFFSET
    yaws = np.radians([0.0, 90.0, 180.0, -45.0])
    np.testing.assert_array_equal(_penalty(cup, yaws), 0.0)
    np.testing.assert_array_equal(_penalty(_object([_cylinder(rng, 0.4, 0.0, 1.0)]), yaws), 0.0)


def test_a_generated_mugs_handle_is_within_the_window_in_the_generators_frame():
    """The generator's mugs put their first handle at +x (``repair_jax.data.mugs``): undamaged,
    every one of a few seeds is kept by the prior and ruled out a half turn away."""
    budgets = Budgets(num_points=1024, max_parts=4, points_per_part=128)
    for seed in range(4):
        ex = repair.make_repair_example(shapes.generate("mug", seed), seed, budgets=budgets)
        obj = tuple(np.asarray(x)[None] for x in (ex.target, ex.point_mask, ex.part_mask))
        assert _penalty(obj, [0.0]).tolist() == [0.0], seed
        assert _penalty(obj, [np.pi]).tolist() == [facing.PRIOR_PENALTY], seed


def test_the_prior_chooses_the_hypothesis_with_the_handle_at_plus_x(mug):
    """Given a half turn off, to a model whose scores cannot tell the hypotheses apart: without
    the prior the first hypothesis (the wrong one) is kept, with it the handle goes to +x."""
    points, point_mask, part_mask = _turned(mug, np.pi)
    budgets = Budgets(num_points=4 * N, max_parts=4, points_per_part=N)
    one = repair.RepairBatch(
        points=points.astype(np.float32),
        point_mask=point_mask,
        part_mask=part_mask,
        centers=np.where(
            part_mask[..., None],
            np.where(point_mask[..., None], points, 0.0).sum(2)
            / np.maximum(point_mask.sum(2), 1)[..., None],
            0.0,
        ).astype(np.float32),
        adjacency=np.ones((1, 4, 4), bool) & part_mask[:, :, None] & part_mask[:, None, :],
        target=points.astype(np.float32),
    )

    def still(stacked):
        t = np.zeros((*np.shape(stacked.part_mask), 3), np.float32)
        q = np.zeros((*np.shape(stacked.part_mask), 4), np.float32)
        q[..., 0] = 1.0
        return t, q

    gaps = {}
    for prior in ("none", "handle"):
        pred = F.predict_any_frame(still, one, budgets, hypotheses=4, facing_prior=prior)
        gaps[prior] = abs((np.degrees(pred.frames[0].yaw + np.pi) + 180.0) % 360.0 - 180.0)
    assert gaps["handle"] < facing.HANDLE_WINDOW_DEG, gaps
    assert gaps["none"] > 60.0, gaps
