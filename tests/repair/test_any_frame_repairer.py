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


def test_so3_frame_resolves_relative_and_checks(checkpoint_path, tmp_path):
    """``frame="so3"`` takes its poses relative to the rest unless told otherwise, whatever the
    checkpoint records for a known up axis; a given choice is kept and a wrong one refused."""
    from repair_jax.repair.evaluate import so3_one_motion

    r = inference.Repairer.from_pretrained(checkpoint_path, frame="so3")
    assert (r.frame, r.one_motion) == ("so3", "relative")
    own = inference.Repairer.from_pretrained(checkpoint_path, frame="so3", one_motion="own")
    assert own.one_motion == "own"
    model, params, budgets, config = ckpt.load_checkpoint(checkpoint_path)
    config = {**config, "inference": {"one_motion": "own"}}
    assert inference.Repairer(model, params, budgets, config=config).one_motion == "own"
    assert inference.Repairer(model, params, budgets, config=config, frame="so3").one_motion == (
        "relative"
    )
    assert (so3_one_motion(None), so3_one_motion("own")) == ("relative", "own")
    with pytest.raises(ValueError, match="one_motion"):
        so3_one_motion("rest")
    with pytest.raises(ValueError, match="one_motion"):
        inference.Repairer(model, params, budgets, frame="so3", one_motion="rest")


def test_so3_frame_gets_the_same_repair_in_any_orientation(checkpoint_path):
    """``frame="so3"``: an object turned anyhow (not about z only), scaled and moved gets the
    same repair, moved along: the twelve tilts stand the cloud's hull faces and principal axes
    up, which turn with it, their x axes its principal axes (one whose sign flips is a half turn
    about the new z, one of the 4 yaw hypotheses), so the turned input's hypotheses are the
    original's, permuted. It is ``predict_any_frame`` with ``up="hull+pca"`` over the poses
    relative to the rest;
    ``up_hypotheses="pca"`` is another repair, and so is ``frame="any"`` on the turned input."""
    so3 = inference.Repairer.from_pretrained(
        checkpoint_path, batch_size=2, frame="so3", moved_parts="one"
    )
    points, ids = sampling.sample_surface_points(shapes.generate("table", 6), 256, 0)
    fr = F.random_frame(4, so3=True)
    assert fr.tilt is not None and abs(fr.tilt[2, 2]) < 0.9  # the up axis turned well off z
    moved = fr.apply(points).astype(np.float32)
    ref, got = (so3.repair([cloud])[0] for cloud in ((points, ids), (moved, ids)))
    # As in the z-only test above (coordinates up to about 25 here; the map back multiplies by
    # the frame's scale): 1e-3 of that scale separates "the same repair, moved along" from any
    # wrong map (errors ~ 1).
    atol = 1e-3 * max(fr.scale, 1.0)
    np.testing.assert_allclose(got.points_after, fr.apply(ref.points_after), atol=atol)
    assert np.abs(ref.points_after - ref.points_before).max() > 1e-2  # something moved
    anyz = inference.Repairer.from_pretrained(
        checkpoint_path, batch_size=2, frame="any", moved_parts="one"
    )
    other = anyz.repair([(moved, ids)])[0]
    assert np.abs(other.points_after - got.points_after).max() > 1e-1 * fr.scale

    from repair_jax import repair

    every = inference.Repairer.from_pretrained(checkpoint_path, batch_size=2, frame="so3")
    example = repair.make_repair_example(shapes.generate("table", 6), 6, budgets=BUDGETS)
    batch = repair.stack([F.to_frame(example, fr, BUDGETS)])
    relative = jax.jit(
        inference.predictor(every.model, min_points=inference.MIN_SEGMENT_POINTS, relative=True)
    )
    predict = lambda b: every._predict(b, relative)  # noqa: E731
    assert every.up_hypotheses == "hull+pca"
    want = F.predict_any_frame(predict, batch, BUDGETS, hypotheses=4, up="hull+pca")
    got_t, got_q = every.predict_poses_any_frame(batch)
    pca = inference.Repairer.from_pretrained(checkpoint_path, frame="so3", up_hypotheses="pca")
    assert np.abs(pca.predict_poses_any_frame(batch)[0] - got_t).max() > 1e-3
    with pytest.raises(ValueError, match="up_hypotheses"):
        inference.Repairer.from_pretrained("no/such/checkpoint", up_hypotheses="floor")
    # Equal (to float32 rounding of the map back) but for held segments, set to the identity.
    held = inference.held_segments(batch.point_mask, batch.part_mask)
    assert held.any() and not held.all()
    np.testing.assert_array_equal(got_t[held], 0.0)
    np.testing.assert_allclose(got_t[~held], want.translations[~held], rtol=0, atol=1e-6 * fr.scale)
    np.testing.assert_allclose(got_q[~held], want.quaternions[~held], rtol=0, atol=1.2e-7)
