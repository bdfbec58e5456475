"""``Repairer(frame="any")``: an object moved, scaled and turned about z gets the same repair,
moved along; ``frame`` and ``yaw_hypotheses`` are checked and resolved from the checkpoint."""

import jax
import numpy as np
import pytest

from repair_jax import checkpoint as ckpt
from repair_jax.data import sampling, shapes
from repair_jax.parts import Budgets
from repair_jax.repair import frame as F
from repair_jax.repair import inference

BUDGETS = Budgets(num_points=256, max_parts=12, points_per_part=24)
SPEC = {
    "class": "PartGraphPose",
    "kwargs": {"feature_dim": 8, "backbone": [8], "node_dim": 8, "hidden": [8]},
}


@pytest.fixture(scope="module")
def checkpoint_path(tmp_path_factory):
    model = ckpt.build_model(SPEC)
    params = jax.jit(model.init)(jax.random.key(0), *ckpt.example_inputs(BUDGETS))
    rng = np.random.default_rng(1)  # random non-zero poses: every field of the result matters
    params = jax.tree.map(
        lambda x: x + np.float32(0.1) * rng.standard_normal(x.shape, np.float32), params
    )
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    extra = {"repair_config": {"frame_jitter_deg": 45.0}, "inference": {"yaw_hypotheses": 4}}
    ckpt.save_checkpoint(path, model_spec=SPEC, params=params, budgets=BUDGETS, extra=extra)
    return path


def test_frame_resolved_from_the_checkpoint(checkpoint_path):
    r = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2)
    assert (r.frame, r.yaw_hypotheses) == ("any", 4)
    r = inference.Repairer.from_pretrained(checkpoint_path, frame="given", yaw_hypotheses=6)
    assert (r.frame, r.yaw_hypotheses) == ("given", 6)
    with pytest.raises(ValueError, match="frame must be one of"):
        inference.Repairer.from_pretrained(checkpoint_path, frame="canonical")
    with pytest.raises(ValueError, match="yaw_hypotheses"):
        inference.Repairer.from_pretrained(checkpoint_path, yaw_hypotheses=0)


def test_moved_input_gets_the_same_repair_moved_along(checkpoint_path):
    repairer = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2, moved_parts="one")
    points, ids = sampling.sample_surface_points(shapes.generate("table", 6), 256, 0)
    # A turn by a multiple of the hypotheses' spacing (2 pi / 4): the moved input's hypotheses
    # are the original's, permuted, so both put the object in the same canonical frames.
    fr = F.Frame(3 * np.pi / 2, 3.0, np.array([10.0, -4.0, 2.0]))
    moved = fr.apply(points).astype(np.float32)
    # (one call each: object i is resampled with seed + i)
    ref, got = (repairer.repair([cloud])[0] for cloud in ((points, ids), (moved, ids)))
    np.testing.assert_array_equal(got.part_ids, ref.part_ids)
    # The canonical clouds agree up to float32 rounding of coordinates of size <= 25 (a few
    # 1e-6 in units of the moved frame, ~1e-6 in the canonical one); a tiny random network
    # amplifies that well under 100-fold, and the map back multiplies by scale 3: 1e-3 in the
    # moved frame separates "the same repair, moved along" from any wrong map (errors ~ 1).
    np.testing.assert_allclose(got.points_after, fr.apply(ref.points_after), atol=1e-3)
    np.testing.assert_allclose(got.centers, fr.apply(ref.centers), atol=1e-3)
    assert np.abs(ref.points_after - ref.points_before).max() > 1e-2  # something moved


def test_facing_frame_is_any_frame_with_one_hypothesis_and_ignores_position(checkpoint_path):
    """``frame="facing"``: the input's own facing, position and scale from the observed cloud.
    A shifted and scaled (not turned) input gets the same repair moved along, and it equals
    ``frame="any"`` with one yaw hypothesis; ``"given"`` (the model's frame as is) differs on
    the moved input."""
    facing = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2, frame="facing")
    one = inference.Repairer.from_pretrained(
        checkpoint_path, batch_size=2, frame="any", yaw_hypotheses=1
    )
    given = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2, frame="given")
    points, ids = sampling.sample_surface_points(shapes.generate("chair", 3), 256, 0)
    fr = F.Frame(0.0, 0.4, np.array([-6.0, 2.0, 9.0]))
    moved = fr.apply(points).astype(np.float32)
    ref, got = (facing.repair([cloud])[0] for cloud in ((points, ids), (moved, ids)))
    # As in the test above (coordinates <= 10, scale 0.4): 1e-3 separates a map from none.
    np.testing.assert_allclose(got.points_after, fr.apply(ref.points_after), atol=1e-3)
    np.testing.assert_array_equal(one.repair([(points, ids)])[0].points_after, ref.points_after)
    raw = given.repair([(moved, ids)])[0]  # the model's frame as is: another repair
    assert np.abs(raw.points_after - got.points_after).max() > 1e-1


def test_snap_is_resolved_and_reaches_the_any_frame_path(checkpoint_path):
    """``snap`` defaults to the checkpoint's (none recorded here: off); ``snap=True`` makes
    :meth:`Repairer.predict_poses_any_frame` the snapping ``predict_any_frame``."""
    from repair_jax import repair

    assert inference.Repairer.from_pretrained(checkpoint_path).snap is False
    r = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2, snap=True)
    assert r.snap is True
    example = repair.make_repair_example(shapes.generate("table", 6), 6, budgets=BUDGETS)
    fr = F.Frame(1.0, 2.0, np.array([3.0, 1.0, -2.0]))
    batch = repair.stack([F.to_frame(example, fr, BUDGETS)])
    got = r.predict_poses_any_frame(batch)
    predict = lambda b: r._predict(b, r._apply_holding_all)  # noqa: E731
    want = F.predict_any_frame(predict, batch, BUDGETS, hypotheses=4, snap=True)
    # Equal, but for held segments, which the repairer sets to the exact identity (mapped back,
    # predict_any_frame's rounds to 1 - 6e-8): one float32 ulp at 1.
    np.testing.assert_allclose(got[0], want.translations, rtol=0, atol=1e-7)
    np.testing.assert_allclose(got[1], want.quaternions, rtol=0, atol=1.2e-7)
