"""Facing from geometry (repair_jax.repair.facing) and the any-frame prediction that snaps to it
(repair_jax.repair.frame.predict_any_frame(snap=True))."""

from __future__ import annotations

import numpy as np
import pytest

from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import facing
from repair_jax.repair import frame as F

BUDGETS = Budgets(num_points=512, max_parts=8, points_per_part=32)


def _turn(points, yaw):
    return np.asarray(points) @ F.yaw_matrix(yaw)[:2, :2].T


def _area(points2, yaw):
    p = _turn(points2, yaw)
    return float(np.prod(p.max(0) - p.min(0)))


def test_convex_hull_is_convex_contains_every_point_and_is_made_of_them():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 2))
    hull = facing.convex_hull_2d(pts)
    # Every hull vertex is an input point.
    assert all(np.any(np.all(pts == v, axis=1)) for v in hull)
    # Counter-clockwise and convex: every point lies left of (or on) every edge.
    a, b = hull, np.roll(hull, -1, axis=0)
    cross = (b - a)[:, None, 0] * (pts[None, :, 1] - a[:, None, 1]) - (b - a)[:, None, 1] * (
        pts[None, :, 0] - a[:, None, 0]
    )
    assert cross.min() >= -1e-12
    # A square's hull is its 4 corners, whatever lies inside or on its sides.
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0.0], [0.2, 0.7]])
    assert sorted(map(tuple, facing.convex_hull_2d(square))) == [(0, 0), (0, 1), (1, 0), (1, 1)]


def _cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


def _reference_hull(points):
    """Andrew's monotone chain on every point (no prefilter)."""
    p = np.unique(np.asarray(points, np.float64), axis=0)

    def half(seq):
        out = []
        for x in seq:
            while len(out) >= 2 and _cross(out[-1] - out[-2], x - out[-2]) <= 0:
                out.pop()
            out.append(x)
        return out

    return np.asarray(half(p)[:-1] + half(p[::-1])[:-1])


@pytest.mark.parametrize("kind", ["normal", "grid", "line", "thin"])
def test_hull_prefilter_keeps_the_hull_bit_for_bit(kind):
    """The points inside the extreme-point polygon are dropped before the chain: the hull is
    the one of every point, on clouds with duplicates, collinear runs and a line."""
    rng = np.random.default_rng(4)
    pts = {
        "normal": rng.normal(size=(2000, 2)),
        "grid": rng.uniform(-1, 1, size=(2000, 2)).round(1),
        "line": np.stack([np.linspace(0, 1, 50), np.linspace(0, 2, 50)], axis=1),
        "thin": rng.uniform(-1, 1, size=(2000, 2)) * np.array([3.0, 0.01]),
    }[kind]
    np.testing.assert_array_equal(facing.convex_hull_2d(pts), _reference_hull(pts))


@pytest.mark.parametrize("turn", [0.0, 0.3, 1.0, -2.2, np.pi / 2])
def test_min_area_yaw_undoes_the_turn_of_a_rectangle(turn):
    """A 2 x 1 rectangle turned by ``turn``: the yaw that aligns it is ``-turn`` modulo a
    quarter turn, exactly (its hull edges are the rectangle's sides)."""
    rng = np.random.default_rng(1)
    rect = rng.uniform([-1.0, -0.5], [1.0, 0.5], size=(200, 2))
    rect = np.concatenate([rect, [[-1, -0.5], [1, -0.5], [1, 0.5], [-1, 0.5]]])
    seen = np.concatenate([_turn(rect, turn), rng.normal(size=(204, 1))], axis=1)  # any z
    yaw = facing.min_area_yaw(seen)
    assert 0.0 <= yaw < np.pi / 2
    gap = np.mod(yaw + turn + np.pi / 4, np.pi / 2) - np.pi / 4
    assert abs(gap) < 1e-9
    np.testing.assert_allclose(_area(seen[:, :2], yaw), 2.0, rtol=1e-9)


def test_min_area_yaw_is_the_least_area_of_a_fine_grid():
    """On random clouds the exact rectangle is at least as small as the best of 9000 yaws."""
    rng = np.random.default_rng(2)
    grid = np.linspace(0, np.pi / 2, 9000, endpoint=False)
    for _ in range(5):
        pts = rng.normal(size=(80, 3)) * np.array([2.0, 0.7, 1.0])
        c, s = np.cos(grid)[:, None], np.sin(grid)[:, None]
        x, y = pts[None, :, 0] * c - pts[None, :, 1] * s, pts[None, :, 0] * s + pts[None, :, 1] * c
        best = np.min((x.max(1) - x.min(1)) * (y.max(1) - y.min(1)))
        assert _area(pts[:, :2], facing.min_area_yaw(pts)) <= best * (1 + 1e-12)


def test_min_area_yaw_degenerate_and_bad_clouds():
    line = np.stack([np.linspace(0, 1, 10), np.linspace(0, 1, 10), np.zeros(10)], axis=1)
    yaw = facing.min_area_yaw(line)  # the diagonal laid along an axis
    assert np.isclose(np.mod(yaw + np.pi / 4 + 1e-12, np.pi / 2), 1e-12, atol=1e-9)
    assert facing.min_area_yaw(np.ones((4, 3))) == 0.0
    with pytest.raises(ValueError, match="NaN"):
        facing.min_area_yaw(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match=r"\[M, 3\]"):
        facing.min_area_yaw(np.ones((5, 4)))


def test_snapped_yaws_are_quarter_turns_and_the_nearest_whole_one():
    rng = np.random.default_rng(3)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-0.5, 0.5) for z in (0, 1)], float)
    rect = np.concatenate([rng.uniform([-1, -0.5, 0], [1, 0.5, 1], size=(100, 3)), corners])
    seen = rect @ F.yaw_matrix(0.2).T
    yaws = facing.snapped_yaws(seen, seen, seen, chosen_yaw=2.0)
    assert yaws.shape == (5,)
    np.testing.assert_allclose(np.diff(yaws[:4]), np.pi / 2, atol=1e-12)
    turns = np.mod(yaws + 0.2 + np.pi / 4, np.pi / 2) - np.pi / 4
    np.testing.assert_allclose(turns, 0.0, atol=1e-9)  # each one aligns the rectangle
    # the last: the quarter turn nearest the chosen yaw (-0.2 + pi / 2 + ... nearest 2.0)
    assert abs(np.mod(yaws[4] - 2.0 + np.pi, 2 * np.pi) - np.pi) <= np.pi / 4 + 1e-9
    # too few staying points: the observed cloud stands in
    np.testing.assert_allclose(facing.snapped_yaws(seen, seen[:2], seen, 2.0), yaws)


@pytest.mark.parametrize("bad", ["yes", 1, 0.0])
def test_snap_must_be_a_bool(bad):
    with pytest.raises(ValueError, match="snap must be True, False or None"):
        facing.checked_snap(bad)
    with pytest.raises(ValueError, match="snap must be True, False or None"):
        repair.Repairer.from_pretrained("chairs", snap=bad)  # refused before loading
    with pytest.raises(ValueError, match="snap must be True, False or None"):
        facing.resolve_snap(None, {"inference": {"snap": "true"}})  # a corrupt config is named


def test_resolve_snap_and_the_shipped_choices():
    assert facing.resolve_snap(None, None) is facing.DEFAULT_SNAP
    assert facing.resolve_snap(None, {"inference": {"snap": True}}) is True
    assert facing.resolve_snap(False, {"inference": {"snap": True}}) is False
    import json

    from repair_jax.checkpoint import SHIPPED_DIR

    # What docs/any_frame/snap/ measured: chairs and tables gain, mugs lose.
    want = {"chairs": True, "tables": True, "mugs": False}
    for name, snap in want.items():
        config = json.loads((SHIPPED_DIR / name / "config.json").read_text())
        assert facing.resolve_snap(None, config) is snap, name
    assert repair.Repairer.from_pretrained("tables").snap is True
    assert repair.Repairer.from_pretrained("tables", snap=False).snap is False


# ------------------------------------------------------------------------------------------
# predict_any_frame(snap=True) with an oracle that is right only in the exact facing
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def table():
    return repair.make_repair_example(shapes.generate("table", 4), 4, budgets=BUDGETS)


def _masked_mean(x, mask):
    w = mask.astype(np.float64)[..., None]
    return (np.asarray(x, np.float64) * w).sum(-2) / np.maximum(w.sum(-2), 1.0)


def _oracle(example):
    """A "model" that moves every segment's centre to where the undamaged object has it in the
    damaged cloud's bounding-box frame at the generator's facing, with no rotation: right in
    that exact facing, wrong (every segment moved) a few degrees off it."""
    canon = F.bbox_frame(F.observed_points(example), 0.0)
    ref = canon.apply(_masked_mean(example.target, example.point_mask)).astype(np.float32)

    def predict(stacked):
        t = np.where(stacked.part_mask[..., None], ref[None] - stacked.centers, 0.0)
        q = np.broadcast_to(np.array([1.0, 0, 0, 0], np.float32), (*t.shape[:-1], 4))
        return t.astype(np.float32), q.copy()

    return predict


def test_snap_finds_a_facing_between_the_hypotheses(table):
    """Turned 0.1 rad off every hypothesis, the grid's best repair leaves the table wrong; the
    snapped yaw is the facing of the sampled table's minimum-area rectangle (its 32 points per
    part miss the top's corners by a little: 0.02 rad here), where the oracle's repair is
    several times closer."""
    k = 4  # as the next test: the same stacked shapes, compiled once
    fr = F.Frame(2 * np.pi * 3 / k + 0.1, 2.0, np.array([4.0, -1.0, 0.5]))
    moved = repair.stack([F.to_frame(table, fr, BUDGETS)])
    want = _masked_mean(table.target, table.point_mask)[table.part_mask]
    errors = {}
    for snap in (False, True):
        pred = F.predict_any_frame(_oracle(table), moved, BUDGETS, hypotheses=k, snap=snap)
        after = geometry.apply_pose_about(
            moved.points[0], moved.centers[0], pred.translations[0], pred.quaternions[0]
        )
        got = _masked_mean(fr.invert(np.asarray(after)), table.point_mask)[table.part_mask]
        errors[snap] = np.abs(got - want).max()
        gap = abs(np.mod(pred.frames[0].yaw + fr.yaw + np.pi, 2 * np.pi) - np.pi)
        assert gap < (0.03 if snap else 0.11), (snap, gap)
        assert gap > (0.0 if snap else 0.09), (snap, gap)  # the grid's best: 0.1 rad off
    assert errors[True] < errors[False] / 3, errors


def test_snap_with_refinement_and_one_hypothesis(table):
    """With refinement the six candidates are refined and compared after it; with a single
    hypothesis there is nothing to snap (the same answer as without)."""
    fr = F.Frame(0.7, 1.5, np.array([0.0, 2.0, 0.0]))
    moved = repair.stack([F.to_frame(table, fr, BUDGETS)])
    predict = _oracle(table)
    pred = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=4, snap=True, refine=2)
    assert pred.kept is not None and pred.kept.shape == (1, BUDGETS.max_parts)
    assert abs(np.mod(pred.frames[0].yaw + fr.yaw + np.pi, 2 * np.pi) - np.pi) < 0.03
    a = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=1, snap=True)
    b = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=1, snap=False)
    np.testing.assert_array_equal(a.translations, b.translations)
    assert a.frames[0].yaw == b.frames[0].yaw == 0.0


def test_snap_ignores_padding(table):
    """Garbage under the masks (padded part slots and padded points) changes neither the
    snapped frame nor a real segment's pose."""
    assert not table.part_mask.all()  # the fixture has padded part slots
    rng = np.random.default_rng(5)
    junk = table._replace(
        points=np.where(
            table.point_mask[..., None] & table.part_mask[:, None, None],
            table.points,
            rng.uniform(-50, 50, table.points.shape).astype(np.float32),
        ),
        centers=np.where(table.part_mask[:, None], table.centers, 99.0).astype(np.float32),
    )
    fr = F.Frame(2 * np.pi * 3 / 4 + 0.1, 2.0, np.array([4.0, -1.0, 0.5]))
    got = {}
    for name, ex in (("clean", table), ("junk", junk)):
        moved = repair.stack([F.to_frame(ex, fr, BUDGETS)])
        got[name] = F.predict_any_frame(_oracle(table), moved, BUDGETS, hypotheses=4, snap=True)
    m = table.part_mask
    assert got["clean"].frames[0].yaw == got["junk"].frames[0].yaw
    np.testing.assert_array_equal(got["clean"].translations[0][m], got["junk"].translations[0][m])
    np.testing.assert_array_equal(got["clean"].quaternions[0][m], got["junk"].quaternions[0][m])
