"""Iterative refinement (repair_jax.repair.refine): the pose algebra, the iteration itself
against a model whose answers are known in closed form, and where it enters the API."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import frame as F
from repair_jax.repair import refine as R

BUDGETS = Budgets(num_points=512, max_parts=8, points_per_part=32)
JITTER = np.float32(1e-3)  # what the test model asks of a segment already in place


@pytest.fixture(scope="module")
def example():
    ex = repair.make_repair_example(shapes.generate("chair", 3), 3, budgets=BUDGETS)
    gap = _segment_means(ex.target[None], ex) - _segment_means(ex.points[None], ex)
    # the test below needs a damage that moved a segment's mean
    assert np.max(np.linalg.norm(gap[0], axis=-1)) > 0.05
    return ex


def _segment_means(points, ex):
    w = (ex.point_mask & ex.part_mask[:, None])[None, ..., None].astype(np.float64)
    return np.sum(points * w, -2) / np.maximum(w.sum(-2), 1.0)


def damped_model(example, rate=0.5):
    """A "model" of known answers: it moves each displaced segment's mean ``rate`` of the way
    to the undamaged mean (no rotation), and asks ``JITTER`` of every segment in place."""
    target = _segment_means(example.target[None], example)[0]

    def predict(stacked):
        now = _segment_means(np.asarray(stacked.points, np.float64), example)
        gap = target[None] - now
        t = rate * gap
        t = np.where(np.linalg.norm(gap, axis=-1, keepdims=True) < 1e-6, JITTER, t)
        t = np.where(stacked.part_mask[..., None], t, 0.0).astype(np.float32)
        q = np.broadcast_to(np.float32([1, 0, 0, 0]), (*t.shape[:-1], 4)).copy()
        return t, q

    return predict


def test_compose_poses_is_applying_one_then_the_other():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 20, 3)).astype(np.float32)
    c = pts.mean(1)
    t1, t2 = (rng.normal(scale=0.3, size=(5, 3)).astype(np.float32) for _ in range(2))
    q1, q2 = (geometry.quat_normalize(jnp.asarray(rng.normal(size=(5, 4)))) for _ in range(2))
    once = geometry.apply_pose_about(pts, c, t1, q1)
    c2 = np.asarray(once).mean(1)
    twice = geometry.apply_pose_about(once, c2, t2, q2)
    t, q = R.compose_poses((t1, q1), (t2, q2), c, c2)
    got = geometry.apply_pose_about(pts, c, t, q)
    # float32 on coordinates of size <= ~5: each of the ~10 chained ops rounds by 2^-24 x 5,
    # i.e. 3e-7; 1e-5 leaves a 30x margin, and a wrong composition is off by O(0.1).
    np.testing.assert_allclose(np.asarray(got), np.asarray(twice), atol=1e-5)


@pytest.mark.parametrize("passes", [0, 1, 3])
def test_refinement_iterates_the_model_on_the_kept_segment_only(example, passes):
    """With the damped model, the damaged segment's mean closes ``1 - 0.5 ** (passes + 1)`` of
    its gap (each pass halves what is left), and every segment the one-motion prior did not
    keep keeps its first pose exactly (the model's jitter there is never composed)."""
    batch = repair.stack([example])
    predict = damped_model(example)
    t0, q0 = predict(batch)
    t, q, kept = R.refine_poses(predict, batch, t0, q0, BUDGETS, passes=passes)
    gap = _segment_means(example.target[None], example) - _segment_means(batch.points, example)
    moved = np.linalg.norm(gap[0], axis=-1) > 1e-6
    np.testing.assert_array_equal(kept[0], moved & example.part_mask)
    want = (1 - 0.5 ** (passes + 1)) * gap[0][moved]
    # float32 sums over <= 32 points of size <= 1: about 1e-6 per pass; 1e-5 with margin, and
    # a missing or extra pass is off by 0.5 ** (passes + 2) x the gap (>= 0.003).
    np.testing.assert_allclose(t[0][moved], want, atol=1e-5)
    np.testing.assert_array_equal(t[0][~moved], t0[0][~moved])
    np.testing.assert_array_equal(q[0][~moved], q0[0][~moved])
    kt, kq = R.keep_refined(t, q, kept)
    np.testing.assert_array_equal(kt[0][~kept[0]], 0.0)
    identity = np.tile(np.float32([1, 0, 0, 0]), (int((~kept[0]).sum()), 1))
    np.testing.assert_array_equal(kq[0][~kept[0]], identity)


def test_refined_predictor_without_passes_is_the_one_motion_prior(example):
    batch = repair.stack([example, example])
    predict = damped_model(example)
    t0, q0 = predict(batch)
    want = repair.keep_one_motion(*map(jnp.asarray, (*repair.model_inputs(batch)[:4], t0, q0)))
    got = R.refined_predictor(predict, BUDGETS, passes=0, moved_parts="one")(batch)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, np.asarray(w))
    t_all, _ = R.refined_predictor(predict, BUDGETS, passes=0, moved_parts="all")(batch)
    np.testing.assert_array_equal(t_all, t0)


def test_predict_any_frame_refines_in_the_chosen_frame(example):
    """In a moved frame, the damped model's three refined passes close 15/16 of the damaged
    segment's gap, mapped back to the input's frame (one pass: half)."""
    fr = F.Frame(0.0, 2.5, np.array([3.0, -7.0, 1.0]))
    moved = repair.stack([F.to_frame(example, fr, BUDGETS)])
    canon = F.bbox_frame(F.observed_points(moved, 0), 0.0)
    model_ex = F.to_frame(F.to_frame(example, fr, BUDGETS), canon, BUDGETS)
    predict = damped_model(model_ex)
    gap = _segment_means(example.target[None], example) - _segment_means(
        example.points[None], example
    )
    mask = np.linalg.norm(gap[0], axis=-1) > 1e-6
    for refine, share in ((0, 0.5), (3, 15 / 16)):
        pred = F.predict_any_frame(predict, moved, BUDGETS, hypotheses=1, refine=refine)
        assert (pred.kept is None) == (refine == 0)
        after = geometry.apply_pose_about(
            moved.points[0], moved.centers[0], pred.translations[0], pred.quaternions[0]
        )
        back = fr.invert(np.asarray(after)).astype(np.float32)[None]
        closed = _segment_means(back, example) - _segment_means(example.points[None], example)
        # frame round trips at scale 2.5 and offset ~8: 1e-4 (as tests/repair/test_frame.py)
        np.testing.assert_allclose(closed[0][mask], share * gap[0][mask], atol=1e-4)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_refine_must_be_a_count(bad):
    with pytest.raises(ValueError, match="refine must be an integer >= 0"):
        R.checked_passes(bad)
    with pytest.raises(ValueError, match="refine must be an integer >= 0"):
        repair.Repairer.from_pretrained("chairs", refine=bad)  # refused before loading
    with pytest.raises(ValueError, match="passes must be an integer >= 0"):
        R.refine_poses(None, None, None, None, BUDGETS, passes=bad)
    assert R.checked_passes(None) == R.DEFAULT_REFINE_PASSES and R.checked_passes(0) == 0


@pytest.mark.parametrize("contraction, applied", [(None, 3), (0.7, 3), (0.3, 0)])
def test_contraction_stops_an_object_whose_corrections_do_not_shrink(example, contraction, applied):
    """The damped model's corrections halve every round: a bound of 0.7 lets all three
    through, one of 0.3 stops the object at its first poses."""
    batch = repair.stack([example])
    predict = damped_model(example)
    t0, q0 = predict(batch)
    t, _, kept = R.refine_poses(predict, batch, t0, q0, BUDGETS, passes=3, contraction=contraction)
    gap = _segment_means(example.target[None], example) - _segment_means(batch.points, example)
    moved = kept[0]
    want = (1 - 0.5 ** (applied + 1)) * gap[0][moved]
    np.testing.assert_allclose(t[0][moved], want, atol=1e-5)


def test_passes_come_from_the_argument_then_the_checkpoint_then_the_default():
    recorded = {"inference": {"refine": 0}}
    assert R.resolve_passes(None, recorded) == 0
    assert R.resolve_passes(2, recorded) == 2
    assert R.resolve_passes(None, {}) == R.DEFAULT_REFINE_PASSES
    assert R.resolve_passes(None, None) == R.DEFAULT_REFINE_PASSES
    with pytest.raises(ValueError, match="refine must be an integer >= 0"):
        R.resolve_passes(None, {"inference": {"refine": -3}})  # a corrupt config is named


def test_shipped_checkpoints_record_their_measured_passes():
    """``tables`` refines 6 passes, the others none (``docs/any_frame/refine/``); a Repairer
    loaded by name takes the recorded value unless told otherwise."""
    import json

    from repair_jax.checkpoint import SHIPPED_DIR

    want = {"tables": 6, "chairs": 0, "mugs": 0}
    for name, passes in want.items():
        config = json.loads((SHIPPED_DIR / name / "config.json").read_text())
        assert R.resolve_passes(None, config) == passes, name
    assert repair.Repairer.from_pretrained("tables").refine == 6
    assert repair.Repairer.from_pretrained("tables", refine=0).refine == 0


def _padded(batch):
    """``batch`` with one more part slot: garbage points under a False part mask."""

    def slot(x, value, axis=1):
        shape = list(x.shape)
        shape[axis] = 1
        return np.concatenate([x, np.full(shape, value, x.dtype)], axis=axis)

    return batch._replace(
        points=slot(batch.points, 9.0),
        target=slot(batch.target, 9.0),
        point_mask=slot(batch.point_mask, True),
        part_mask=slot(batch.part_mask, False),
        centers=slot(batch.centers, 9.0),
        adjacency=slot(slot(batch.adjacency, False, 1), False, 2),
    )


def test_a_padded_part_slot_changes_nothing(example):
    """Refinement of a batch with an extra padded slot gives the unpadded poses on the real
    slots (the stand-in model sees only the real ones; it answers 5.0 for the padded slot,
    which the refinement must neither keep nor compose)."""
    batch = repair.stack([example])
    predict = damped_model(example)
    p = BUDGETS.max_parts

    def padded_predict(stacked):
        t, q = predict(stacked._replace(**{f: getattr(stacked, f)[:, :p] for f in _REAL}))
        t = np.concatenate([t, np.full((t.shape[0], 1, 3), 5.0, np.float32)], 1)
        q = np.concatenate([q, np.full((q.shape[0], 1, 4), 0.5, np.float32)], 1)
        return t, q

    t0, q0 = predict(batch)
    want = R.refine_poses(predict, batch, t0, q0, BUDGETS, passes=3)
    pb = _padded(batch)
    pt0, pq0 = padded_predict(pb)
    got = R.refine_poses(padded_predict, pb, pt0, pq0, BUDGETS, passes=3)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g[:, :p], w)
    assert not got[2][0, p]  # the padded slot is never kept


_REAL = ("points", "target", "point_mask", "part_mask", "centers")


def test_compose_poses_jit_equals_eager():
    import jax

    rng = np.random.default_rng(3)
    t1, t2 = (rng.normal(scale=0.3, size=(8, 3)).astype(np.float32) for _ in range(2))
    q1, q2 = (geometry.quat_normalize(jnp.asarray(rng.normal(size=(8, 4)))) for _ in range(2))
    c, c2 = (rng.normal(size=(8, 3)).astype(np.float32) for _ in range(2))
    with jax.disable_jit():  # compose_poses is jitted itself: the reference runs op by op
        eager = R.compose_poses((t1, q1), (t2, q2), c, c2)
    jitted = R.compose_poses((t1, q1), (t2, q2), c, c2)
    for e, j in zip(eager, jitted, strict=True):
        # the same float32 ops, fused or not: a few ulps of values of size <= ~5
        np.testing.assert_allclose(np.asarray(j), np.asarray(e), rtol=1e-5, atol=1e-6)


def test_mean_motion_padded_equals_unpadded_and_jit_equals_eager():
    import jax

    rng = np.random.default_rng(4)
    b, p, n = 2, 3, 5
    pts = rng.normal(size=(b, p, n, 3)).astype(np.float32)
    c = pts.mean(-2)
    t = rng.normal(scale=0.2, size=(b, p, 3)).astype(np.float32)
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(b, p, 4)))))
    mask = np.ones((b, p, n), bool)
    ref = np.asarray(R.mean_motion(pts, mask, c, t, q))
    # By hand: the mean over all points of |R (x - c) + c + t - x|.
    moved = np.einsum(
        "bpij,bpnj->bpni", np.asarray(geometry.quat_to_matrix(q)), pts - c[:, :, None]
    )
    disp = np.linalg.norm(moved + (c + t)[:, :, None] - pts, axis=-1)
    np.testing.assert_allclose(ref, disp.mean((1, 2)), rtol=1e-5)
    # One more part slot and two more point slots, full of garbage and masked out.
    big = np.full((b, p + 1, n + 2, 3), 1e3, np.float32)
    big[:, :p, :n] = pts
    big_mask = np.zeros((b, p + 1, n + 2), bool)
    big_mask[:, :p, :n] = True
    pad = lambda a, v: np.concatenate([a, np.full((b, 1, a.shape[-1]), v, a.dtype)], 1)  # noqa: E731
    padded = R.mean_motion(big, big_mask, pad(c, 7.0), pad(t, 5.0), pad(q, 0.5))
    # Masked slots add exact zeros; the 15 positive terms may be summed in another order
    # (<= 15 u relative, u = 2**-24) and the mean of the padded shape divides the same count.
    np.testing.assert_allclose(np.asarray(padded), ref, rtol=2 * 15 * 2.0**-24)
    with jax.disable_jit():
        eager = R.mean_motion(pts, mask, c, t, q)
    np.testing.assert_allclose(np.asarray(eager), ref, rtol=1e-5)
