"""Canonical frames and yaw hypotheses (repair_jax.repair.frame): the maps, and the selection
with an oracle model that knows where every part of the undamaged object belongs."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import frame as F

BUDGETS = Budgets(num_points=512, max_parts=8, points_per_part=32)

# float32 points of magnitude <= ~25 (scale 5, offset 20) carry a relative rounding of 2^-24,
# i.e. an absolute error of about 25 * 6e-8 = 1.5e-6 per coordinate and per map; a round trip
# through two float32 roundings and a rotation stays well under 1e-4 of the frame's units.
ATOL = 1e-4


@pytest.fixture(scope="module")
def example():
    return repair.make_repair_example(shapes.generate("chair", 3), 3, budgets=BUDGETS)


def test_frame_apply_invert_then():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    a, b = F.random_frame(1), F.random_frame(2)
    np.testing.assert_allclose(a.invert(a.apply(x)), x, atol=1e-9)
    np.testing.assert_allclose(a.then(b).apply(x), b.apply(a.apply(x)), atol=1e-9)
    assert 0.3 <= a.scale <= 5.0 and np.linalg.norm(a.offset) <= 20.0


def test_bbox_frame_of_a_generated_object_is_the_identity():
    obj = shapes.generate("table", 5)
    pts = np.concatenate([m.vertices for m in obj.meshes])
    fr = F.bbox_frame(pts, 0.0)
    # generate() normalises exactly this way, so the frame is the identity up to float64.
    assert fr.scale == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(fr.offset, 0.0, atol=1e-9)
    # and the frame of the same cloud moved anywhere maps it back to the same place
    moved = F.random_frame(7)
    again = F.bbox_frame(moved.apply(pts), -moved.yaw)
    np.testing.assert_allclose(again.apply(moved.apply(pts)), pts, atol=1e-9)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.full((4, 3), np.nan), np.ones((5, 3))])
def test_bbox_frame_refuses_bad_clouds(bad):
    with pytest.raises(ValueError, match="bbox_frame"):
        F.bbox_frame(bad)


def test_up_hypotheses_are_rotations_and_one_finds_the_up_axis():
    # A box longest along its up axis: the first principal axis is up, so a hypothesis maps the
    # true up (here the tilt's image of z) to +z.
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, size=(400, 3)) * np.array([0.3, 0.5, 1.5])
    tilt = F.random_frame(5, so3=True).tilt
    seen = pts @ tilt.T
    hyps = F.up_hypotheses(seen)
    assert len(hyps) == 6
    for h in hyps:
        np.testing.assert_allclose(h @ h.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(h) == pytest.approx(1.0)
    ups = [h @ (tilt @ np.array([0.0, 0.0, 1.0])) for h in hyps]
    assert max(u[2] for u in ups) == pytest.approx(1.0, abs=1e-2)


def test_frame_then_with_tilts():
    x = np.random.default_rng(4).normal(size=(20, 3))
    a, b = F.random_frame(1, so3=True), F.random_frame(2)
    np.testing.assert_allclose(a.then(b).apply(x), b.apply(a.apply(x)), atol=1e-9)
    np.testing.assert_allclose(b.then(a).apply(x), a.apply(b.apply(x)), atol=1e-9)


def test_yaw_hypotheses_checked():
    assert np.allclose(F.yaw_hypotheses(4), [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    with pytest.raises(ValueError, match="count"):
        F.yaw_hypotheses(0)


@pytest.mark.parametrize("so3", [False, True])
def test_poses_from_frame_commute_with_the_frame(example, so3):
    """Applying a pose in the frame, then mapping back, equals applying the mapped pose."""
    fr = F.random_frame(11, so3=so3)
    assert (fr.tilt is not None) == so3
    moved = F.to_frame(example, fr, BUDGETS)
    rng = np.random.default_rng(1)
    t = rng.normal(size=(BUDGETS.max_parts, 3)).astype(np.float32)
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(BUDGETS.max_parts, 4)))))
    in_frame = geometry.apply_pose_about(moved.points, moved.centers, t, q)
    tb, qb = F.poses_from_frame(t, q, fr)
    direct = geometry.apply_pose_about(example.points, example.centers, tb, qb)
    m = example.point_mask & example.part_mask[:, None]
    back = fr.invert(np.asarray(in_frame))
    np.testing.assert_allclose(back[m], np.asarray(direct)[m], atol=ATOL * 5 / fr.scale)


def oracle_predict(reference: repair.RepairBatch):
    """A "model" that moves every segment's centre to where the reference (the generator's
    frame) has it, with no rotation: right in the facing it knows, wrong elsewhere."""

    def predict(stacked):
        b = stacked.points.shape[0]
        ref_centers = np.broadcast_to(reference.centers_ref, (b, *reference.centers_ref.shape))
        t = np.where(stacked.part_mask[..., None], ref_centers - stacked.centers, 0.0)
        q = np.broadcast_to(np.array([1.0, 0, 0, 0], np.float32), (*t.shape[:-1], 4))
        return t.astype(np.float32), q.copy()

    return predict


def _facing_reference(example):
    """The oracle's reference: centres of the undamaged parts in the canonical frame of the
    damaged cloud at the generator's facing (which is where the model's frame puts them)."""
    canon = F.bbox_frame(F.observed_points(example), 0.0)
    ref = np.where(
        example.part_mask[:, None],
        canon.apply(_masked_mean(example.target, example.point_mask)),
        0.0,
    )
    return type("Ref", (), {"centers_ref": ref.astype(np.float32)})


def test_predict_any_frame_picks_the_facing_and_maps_back(example):
    """An undamaged-target oracle: only the hypothesis of the generator's facing moves nothing
    but the damaged part, so it is chosen, and its poses restore the object in the input's
    frame."""
    holder = _facing_reference(example)
    k = 8
    for turn in [0, 3, 6]:  # exact multiples of the hypotheses' spacing
        fr = F.Frame(2 * np.pi * turn / k, 2.5, np.array([3.0, -7.0, 1.0]))
        moved = repair.stack([F.to_frame(example, fr, BUDGETS)])
        pred = F.predict_any_frame(oracle_predict(holder), moved, BUDGETS, hypotheses=k)
        chosen = pred.frames[0]
        # the chosen yaw undoes the applied one (mod 2 pi)
        assert np.isclose(np.cos(chosen.yaw + fr.yaw), 1.0, atol=1e-6), (turn, chosen.yaw)
        assert pred.scores.shape == (1, k) and np.argmin(pred.scores[0]) == (-turn) % k
        # the poses, applied in the input's frame, put every segment centre where it belongs
        after = geometry.apply_pose_about(
            moved.points[0], moved.centers[0], pred.translations[0], pred.quaternions[0]
        )
        after_gen = fr.invert(np.asarray(after))
        want = _masked_mean(example.target, example.point_mask)
        got = _masked_mean(after_gen.astype(np.float32), example.point_mask)
        np.testing.assert_allclose(got[example.part_mask], want[example.part_mask], atol=1e-3)


def test_sampler_frame_jitter_puts_examples_in_the_bbox_frame(example):
    from repair_jax.data.damage import DamageConfig

    ex = example
    gt = np.where(ex.part_mask[:, None], np.arange(BUDGETS.max_parts)[:, None], -1)
    gt = np.broadcast_to(gt, ex.point_mask.shape)
    arrays = {
        "points": ex.target[None],
        "point_mask": ex.point_mask[None],
        "part_mask": ex.part_mask[None],
        "part_gt_ids": gt[None],
        "cloud": ex.target[ex.point_mask & ex.part_mask[:, None]][None],
        "cloud_gt_ids": gt[ex.point_mask & ex.part_mask[:, None]][None],
    }
    plain = repair.DamageSampler(arrays, 1, 0, DamageConfig(), BUDGETS)(0)
    jit = repair.DamageSampler(arrays, 1, 0, DamageConfig(), BUDGETS, frame_jitter_deg=20.0)(0)
    m = jit.point_mask[0] & jit.part_mask[0][:, None]
    pts = jit.points[0][m]
    lo, hi = pts.min(0), pts.max(0)
    assert np.max(hi - lo) == pytest.approx(1.0, abs=1e-5)  # largest extent 1
    assert lo[2] == pytest.approx(0.0, abs=1e-6)  # on the floor
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=1e-5)  # centred on x/y
    # the same damage (drawn first), then one similarity for points and targets alike: every
    # point of both maps by one scale (distances to point 0) and z is kept up to that scale
    p0, t0 = plain.points[0][m], plain.target[0][m]
    j0, k0 = jit.points[0][m], jit.target[0][m]
    s = np.linalg.norm(j0 - j0[0], axis=1)[1:] / np.linalg.norm(p0 - p0[0], axis=1)[1:]
    assert np.allclose(s, s[0], rtol=1e-3)
    far = np.linalg.norm(t0 - p0[0], axis=1) > 1e-3  # not point 0 itself (undamaged)
    st = np.linalg.norm(k0 - j0[0], axis=1)[far] / np.linalg.norm(t0 - p0[0], axis=1)[far]
    assert np.allclose(st, s[0], rtol=1e-3)
    np.testing.assert_allclose(j0[:, 2] - j0[0, 2], s[0] * (p0[:, 2] - p0[0, 2]), atol=1e-5)
    with pytest.raises(ValueError, match="frame_jitter_deg"):
        repair.DamageSampler(arrays, 1, 0, DamageConfig(), BUDGETS, frame_jitter_deg=200.0)


def _masked_mean(x, mask):
    w = mask[..., None].astype(np.float64)
    return (np.sum(x * w, -2) / np.maximum(w.sum(-2), 1.0)).astype(np.float32)


def test_residual_motion_padded_equals_unpadded_and_jit_equals_eager(example):
    """An extra padded part slot changes nothing, and the jitted score is the eager one."""
    rng = np.random.default_rng(5)
    p = BUDGETS.max_parts
    t = rng.normal(scale=0.1, size=(p, 3)).astype(np.float32)
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(p, 4)))), np.float32)
    args = (example.points, example.point_mask, example.part_mask, example.centers, t, q)
    eager = F.residual_motion(*map(jnp.asarray, args))
    jitted = F._residual(*map(jnp.asarray, args))
    # the same float32 ops, fused or not: a few ulps of a mean displacement of size <= 1
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=1e-5, atol=1e-7)

    def pad(x, value=0.0):
        extra = np.full((1, *x.shape[1:]), value, x.dtype)
        return np.concatenate([x, extra])

    padded = (
        pad(example.points, 9.0),  # garbage under a False mask
        pad(example.point_mask, True),
        pad(example.part_mask, False),
        pad(example.centers, 9.0),
        pad(t, 5.0),
        pad(q, 0.5),
    )
    got = F.residual_motion(*map(jnp.asarray, padded))
    np.testing.assert_allclose(np.asarray(got), np.asarray(eager), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("size", [1, 3])
def test_evaluate_facing_rows_keep_the_generator_frame_in_every_chunk(example, size):
    """``evaluate_any_frame(moved=False, hypotheses=1)`` (the ``*_facing`` rows): every chunk
    stays in the generator's frame, so an oracle that is right in that facing places every
    moved part whatever the chunk size (a random frame in a later chunk would fail it)."""
    holder = _facing_reference(example)
    batch = repair.stack([example] * 3)
    got = F.evaluate_any_frame(
        oracle_predict(holder), batch, BUDGETS, size, hypotheses=1, moved=False, modes=("all",)
    )["all"]
    assert got["count"] == 3
    assert got["moved_success"] == 1.0 and got["untouched_success"] == 1.0


def _position_dependent_predict(stacked):
    """A "model" whose poses depend on where the segments sit (not only on their shapes)."""
    c = np.asarray(stacked.centers, np.float64)
    t = 0.1 * c**2 * np.asarray(stacked.part_mask)[..., None]
    q = np.concatenate([np.ones((*c.shape[:-1], 1)), 0.1 * c], -1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return t.astype(np.float32), q.astype(np.float32)


def test_reframed_predict_ignores_position_and_scale(example):
    """``reframed`` predicts in each input's own box: the same object given at another
    position and scale gets the same poses once they are mapped back, where the model alone
    does not; an input already in its own box is predicted as is."""
    own = repair.stack([F.to_frame(example, F.bbox_frame(F.observed_points(example)), BUDGETS)])
    fr = F.Frame(0.0, 2.5, np.array([3.0, -7.0, 1.0]))
    moved = repair.stack([F.to_frame(type(example)(*(f[0] for f in own)), fr, BUDGETS)])
    again = F.reframed(_position_dependent_predict, BUDGETS)
    t0, q0 = again(own)
    t1, q1 = F.poses_from_frame(*(x[0] for x in again(moved)), fr)
    np.testing.assert_allclose(t1, t0[0], atol=ATOL)
    np.testing.assert_allclose(q1, q0[0], atol=ATOL)
    raw = F.poses_from_frame(*(x[0] for x in _position_dependent_predict(moved)), fr)
    assert np.max(np.abs(raw[0] - t0[0])) > 100 * ATOL  # the model alone is not invariant
    direct = _position_dependent_predict(own)
    np.testing.assert_allclose(t0, direct[0], atol=ATOL)
    np.testing.assert_allclose(q0, direct[1], atol=ATOL)


def _timid_elsewhere(reference, damaged: int, jitter: float, timid: float):
    """The oracle in the facing it knows, with ``jitter`` along x on every segment but the
    damaged one; in any other hypothesis a model that hardly moves anything (``timid``, each
    segment another way, so that no one motion carries the others): little residual and
    second-pass motion, and no repair."""
    oracle = oracle_predict(reference)

    def predict(stacked):
        t, q = oracle(stacked)
        pm = np.asarray(stacked.part_mask)
        far = np.linalg.norm(t, axis=-1) > 0.05
        knows = (far & (np.arange(t.shape[1]) != damaged)).sum(-1) == 0  # [B]: its facing
        wiggle = np.zeros_like(t)
        wiggle[..., 0] = jitter
        wiggle[:, damaged] = 0.0
        turn = np.arange(t.shape[1])
        lost = np.zeros_like(t)
        lost[..., 0], lost[..., 1] = timid * np.cos(turn), timid * np.sin(turn)
        t = np.where(knows[:, None, None], t + wiggle, lost)
        return np.where(pm[..., None], t, 0.0).astype(np.float32), q

    return predict


def test_decisive_score_prefers_a_repair_over_a_frame_that_moves_nothing(example):
    """A model that in unknown frames moves every segment a little (0.004) leaves less residual
    and second-pass motion than its real repair, whose intact segments jitter by 0.01: the
    ``"motion"`` score picks a timid frame, ``"decisive"`` (over the motion the repair makes) the
    facing, whose poses put the damaged part back; an unknown score is refused."""
    holder = _facing_reference(example)
    damaged = int(np.argmax(np.abs(example.points - example.target).max((-2, -1))))
    fr = F.Frame(0.0, 2.0, np.array([1.0, 2.0, 0.0]))
    moved = repair.stack([F.to_frame(example, fr, BUDGETS)])
    predict = _timid_elsewhere(holder, damaged, jitter=0.01, timid=0.004)
    motion = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=8, score="motion")
    decisive = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=8, score="decisive")
    assert not np.isclose(np.cos(motion.frames[0].yaw), 1.0, atol=1e-6)
    assert np.isclose(np.cos(decisive.frames[0].yaw), 1.0, atol=1e-6)
    t, q = (np.asarray(x) for x in decisive[:2])
    after = fr.invert(
        np.asarray(geometry.apply_pose_about(moved.points[0], moved.centers[0], t[0], q[0]))
    )
    want = _masked_mean(example.target, example.point_mask)[damaged]
    got = _masked_mean(after.astype(np.float32), example.point_mask)[damaged]
    np.testing.assert_allclose(got, want, atol=1e-3)
    with pytest.raises(ValueError, match="score must be one of"):
        F.predict_any_frame(predict, moved, BUDGETS, hypotheses=8, score="votes")


@pytest.mark.parametrize("bad", ["votes", 1, True])
def test_score_must_be_a_known_name(bad):
    with pytest.raises(ValueError, match="score must be one of"):
        F.checked_score(bad)
    with pytest.raises(ValueError, match="score must be one of"):
        repair.Repairer.from_pretrained("tables", score=bad)  # refused before loading
    with pytest.raises(ValueError, match="score must be one of"):
        F.resolve_score(None, {"inference": {"score": bad}})  # a corrupt config is named


def test_resolve_score_and_the_shipped_choices():
    """Given, else the checkpoint's ``inference.score``, else the default; the shipped choices
    are what ``docs/any_frame/ratio/`` measured on the validation objects (tables gain from the
    decisive score, chairs lose, mugs gain one object in 64: the default)."""
    import json

    from repair_jax.checkpoint import SHIPPED_DIR

    assert F.resolve_score(None, None) == F.DEFAULT_SCORE == "motion"
    assert F.resolve_score(None, {"inference": {"score": "decisive"}}) == "decisive"
    assert F.resolve_score("motion", {"inference": {"score": "decisive"}}) == "motion"
    want = {"chairs": "motion", "tables": "decisive", "mugs": "motion"}
    for name, score in want.items():
        config = json.loads((SHIPPED_DIR / name / "config.json").read_text())
        assert F.resolve_score(None, config) == score, name
    assert repair.Repairer.from_pretrained("tables").score == "decisive"
    assert repair.Repairer.from_pretrained("tables", score="motion").score == "motion"


@pytest.mark.parametrize("score", F.SCORES)
def test_hypothesis_scores_padded_equal_unpadded(example, score):
    """An extra padded part slot (garbage under a False mask, any pose) changes neither score
    (one pass: the residual, and for ``"decisive"`` the repair's motion it is divided by)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(11)
    p = BUDGETS.max_parts
    t = rng.normal(scale=0.1, size=(1, p, 3)).astype(np.float32)
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(1, p, 4)))), np.float32)
    fields = ("points", "point_mask", "part_mask", "centers")
    plain = SimpleNamespace(**{f: np.asarray(getattr(example, f))[None] for f in fields})

    def pad(x, value):
        return np.concatenate([x, np.full((1, 1, *x.shape[2:]), value, x.dtype)], axis=1)

    padded = SimpleNamespace(
        points=pad(plain.points, 9.0),
        point_mask=pad(plain.point_mask, True),
        part_mask=pad(plain.part_mask, False),
        centers=pad(plain.centers, 9.0),
    )
    want = F._scores(None, plain, t, q, BUDGETS, 1, score=score)
    got = F._scores(None, padded, pad(t, 5.0), pad(q, 0.5), BUDGETS, 1, score=score)
    # float32 sums over the same real points, the padded slot weighted by 0: a few ulps
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
