"""The facing prior of the yaw hypotheses (repair_jax.repair.facing.top_side,
facing_prior_penalty; predict_any_frame(facing_prior=...)): an object's top side read off its
cloud rules out the hypotheses that turn it away from -y."""

from __future__ import annotations

import json

import numpy as np
import pytest

from repair_jax import repair
from repair_jax.checkpoint import SHIPPED_DIR
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import facing
from repair_jax.repair import frame as F

BUDGETS = Budgets(num_points=512, max_parts=8, points_per_part=32)


@pytest.fixture(scope="module")
def chair():
    return repair.make_repair_example(shapes.generate("chair", 3), 3, budgets=BUDGETS)


def _side(example):
    b = repair.stack([example])
    angle, offset = facing.top_side(b.points, b.point_mask, b.part_mask)
    return float(angle[0]), float(offset[0])


def _wrap(deg):
    return (deg + 180.0) % 360.0 - 180.0


def test_a_chairs_top_is_its_back_at_minus_y(chair):
    """In the generators' frame a chair's back is at -y: its top side points there, past
    the offset the prior needs."""
    angle, offset = _side(chair)
    assert abs(angle) < 30.0, angle
    assert offset > facing.TOP_MIN_OFFSET, offset


@pytest.mark.parametrize("yaw", [0.4, np.pi / 2, -2.5, np.pi])
def test_top_side_turns_with_the_object_and_ignores_scale_and_offset(chair, yaw):
    """Turned by ``yaw`` (any scale and offset), the top side turns by ``yaw``: the angle is
    the object's, not its frame's; the relative offset does not change."""
    angle0, offset0 = _side(chair)
    moved = F.to_frame(chair, F.Frame(yaw, 3.0, np.array([5.0, -2.0, 1.0])), BUDGETS)
    angle, offset = _side(moved)
    assert abs(_wrap(angle - angle0 - np.degrees(yaw))) < 0.05, (angle, angle0)
    assert offset == pytest.approx(offset0, abs=1e-4)


def test_top_side_ignores_padding(chair):
    """Garbage under the masks (padded part slots, padded points) changes nothing."""
    rng = np.random.default_rng(2)
    real = chair.point_mask & chair.part_mask[:, None]
    assert not real.all()  # the fixture has padded points
    junk = chair._replace(
        points=np.where(
            real[..., None],
            chair.points,
            np.where(rng.random(chair.points.shape) < 0.5, np.nan, 50.0),
        ).astype(np.float32)
    )
    assert _side(junk) == pytest.approx(_side(chair), abs=1e-6)
    # An extra part slot under a False part mask, its points marked real: padded == unpadded.
    b = repair.stack([chair])
    slot = np.full((1, 1, *b.points.shape[2:]), 50.0, np.float32)
    angle, offset = facing.top_side(
        np.concatenate([b.points, slot], 1),
        np.concatenate([b.point_mask, np.ones(slot.shape[:3], bool)], 1),
        np.concatenate([b.part_mask, np.zeros((1, 1), bool)], 1),
    )
    assert (float(angle[0]), float(offset[0])) == pytest.approx(_side(chair), abs=1e-9)


def test_the_penalty_rules_out_a_quarter_turn_not_a_small_one(chair):
    """``"top"``: a chair turned a quarter turn (its back along x) is ruled out, one turned 15
    degrees is kept (this chair's top is 22 degrees off -y as generated: its back is damaged);
    ``"none"`` rules out nothing; a centred top (a table's) rules out nothing at any turn."""
    table = repair.make_repair_example(shapes.generate("table", 4), 4, budgets=BUDGETS)
    assert _side(table)[1] < facing.TOP_MIN_OFFSET
    for example, yaws, want in (
        (chair, (0.0, np.radians(15), -np.radians(15)), 0.0),
        (chair, (np.pi / 2, -np.pi / 2, np.pi), facing.PRIOR_PENALTY),
        (table, (0.0, np.pi / 2, np.pi), 0.0),
    ):
        stacked = repair.stack(
            [F.to_frame(example, F.Frame(y, 1.0, np.zeros(3)), BUDGETS) for y in yaws]
        )
        np.testing.assert_array_equal(facing.facing_prior_penalty(stacked, "top"), want)
        np.testing.assert_array_equal(facing.facing_prior_penalty(stacked, "none"), 0.0)


def _still(stacked):
    """A "model" that moves nothing: every hypothesis scores 0, the first one wins the tie."""
    t = np.zeros((*np.shape(stacked.part_mask), 3), np.float32)
    q = np.zeros((*np.shape(stacked.part_mask), 4), np.float32)
    q[..., 0] = 1.0
    return t, q


@pytest.mark.parametrize("snap", [False, True])
def test_the_prior_chooses_the_hypothesis_that_faces_the_models_way(chair, snap):
    """A chair given a quarter turn off, to a model whose scores cannot tell the hypotheses
    apart: without the prior the first hypothesis (the wrong quarter turn) is kept, with it the
    one that puts the back at -y (snapped yaws too are ruled out by it)."""
    fr = F.Frame(np.pi / 2, 2.0, np.array([1.0, 3.0, 0.0]))
    moved = repair.stack([F.to_frame(chair, fr, BUDGETS)])
    gaps = {}
    for prior in ("none", "top"):
        pred = F.predict_any_frame(
            _still, moved, BUDGETS, hypotheses=4, snap=snap, facing_prior=prior
        )
        gaps[prior] = abs(_wrap(np.degrees(pred.frames[0].yaw + fr.yaw)))
    assert gaps["top"] < facing.TOP_WINDOW_DEG, gaps
    assert gaps["none"] > 60.0, gaps
    with pytest.raises(ValueError, match="facing_prior must be one of"):
        F.predict_any_frame(_still, moved, BUDGETS, hypotheses=4, facing_prior="back")


@pytest.mark.parametrize("bad", ["back", 1, True])
def test_facing_prior_must_be_a_known_name(bad):
    with pytest.raises(ValueError, match="facing_prior must be one of"):
        facing.checked_facing_prior(bad)
    with pytest.raises(ValueError, match="facing_prior must be one of"):
        repair.Repairer.from_pretrained("chairs", facing_prior=bad)  # refused before loading
    with pytest.raises(ValueError, match="facing_prior must be one of"):
        facing.resolve_facing_prior(None, {"inference": {"facing_prior": bad}})


def test_resolve_facing_prior_and_the_shipped_choices():
    """Given, else the checkpoint's ``inference.facing_prior``, else ``"none"``; the shipped
    ``chairs`` records ``"top"`` (``docs/any_frame/facing_prior/``), the
    others nothing."""
    assert facing.resolve_facing_prior(None, None) == facing.DEFAULT_FACING_PRIOR == "none"
    assert facing.resolve_facing_prior(None, {"inference": {"facing_prior": "top"}}) == "top"
    assert facing.resolve_facing_prior("none", {"inference": {"facing_prior": "top"}}) == "none"
    want = {"chairs": "top", "tables": "none", "mugs": "none"}
    for name, prior in want.items():
        config = json.loads((SHIPPED_DIR / name / "config.json").read_text())
        assert facing.resolve_facing_prior(None, config) == prior, name
    assert repair.Repairer.from_pretrained("chairs").facing_prior == "top"
    assert repair.Repairer.from_pretrained("chairs", facing_prior="none").facing_prior == "none"
