"""Batched inference: checkpoints round-trip, bad checkpoints fail clearly, no recompilation."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from repair_jax import checkpoint as ckpt
from repair_jax import parts, repair
from repair_jax.data import shapes
from repair_jax.parts import Budgets, pad_parts, stack_batches
from repair_jax.repair import inference

BUDGETS = Budgets(num_points=512, max_parts=16, points_per_part=32)
SPEC = {
    "class": "PartGraphPose",
    "kwargs": {"feature_dim": 16, "backbone": [16], "node_dim": 16, "hidden": [16]},
}


def _perturbed(params):
    rng = np.random.default_rng(3)  # numpy draws: no random-number kernel to compile
    return jax.tree.map(
        lambda x: x + np.float32(0.05) * rng.standard_normal(x.shape, np.float32), params
    )


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    model = ckpt.build_model(SPEC)
    params = _perturbed(jax.jit(model.init)(jax.random.key(0), *ckpt.example_inputs(BUDGETS)))
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    ckpt.save_checkpoint(path, model_spec=SPEC, params=params, budgets=BUDGETS)
    return path, model, params


@pytest.fixture(scope="module")
def chairs():
    return [shapes.generate("chair", s) for s in range(3)]


@pytest.fixture(scope="module")
def examples(chairs):
    """The three chairs as one stacked ``RepairBatch`` (object ``i`` damaged with seed ``i``)."""
    return repair.stack(
        [repair.make_repair_example(c, i, budgets=BUDGETS) for i, c in enumerate(chairs)]
    )


# One Repairer per setting for the module: each instance jits its own predictor, so sharing
# them compiles each predictor once (3 objects in chunks of 2 keep every call at one shape).
@pytest.fixture(scope="module")
def repairer(checkpoint):
    return inference.Repairer.from_pretrained(checkpoint[0], batch_size=2)


@pytest.fixture(scope="module")
def repairer_one(checkpoint):
    return inference.Repairer.from_pretrained(checkpoint[0], batch_size=2, moved_parts="one")


def test_roundtrip_and_predict_matches_model(checkpoint, repairer, examples):
    path, model, params = checkpoint
    rep, ex = repairer, examples
    t, q = rep.predict_poses(ex)
    assert t.shape == (3, 16, 3) and q.shape == (3, 16, 4)
    t_ref, q_ref = jax.jit(model.apply)(params, *repair.model_inputs(ex))  # the model alone
    np.testing.assert_allclose(t, t_ref, atol=1e-5)
    np.testing.assert_allclose(q, q_ref, atol=1e-5)
    # 3 objects in chunks of 2 (the last padded) and then 1 object: one compilation only.
    rep.predict_poses(repair.RepairBatch(*(f[:1] for f in ex)))
    assert rep._apply._cache_size() == 1


def test_repair_objects_clouds_and_meshes(repairer, chairs):
    rep = repairer
    results = rep.repair(chairs[:2])
    assert len(results) == 2
    r = results[0]
    assert r.points_before.shape == r.points_after.shape == (512, 3)
    assert r.translations.shape == (chairs[0].num_parts, 3)
    assert r.mesh is not None and len(r.mesh.faces) == len(chairs[0].combined().faces)
    # A pre-segmented cloud gives the same repair as its parted object.
    cloud = rep.repair([(r.points_before, r.part_ids)])[0]
    np.testing.assert_allclose(cloud.points_after, r.points_after, atol=1e-5)
    assert cloud.mesh is None


def test_bad_inputs_are_clear_errors(repairer):
    rep = repairer
    pts = np.random.default_rng(0).normal(size=(100, 3))
    bad = pts.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        rep.repair([(bad, np.repeat([0, 1], 50))])
    with pytest.raises(ValueError, match="one segment"):
        rep.repair([(pts, np.zeros(100, int))])
    # 20 segments, budget 16: merged as in the test protocol (merge_excess), every point keeps
    # a segment of the padded object; without merge_excess it is an error naming the budget.
    many = (
        np.tile(pts, (2, 1)) + np.repeat(np.arange(20), 10)[:, None] * 0.01,
        np.repeat(np.arange(20), 10),
    )
    merged = rep.repair([many])[0]
    assert merged.translations.shape == (16, 3) and merged.part_ids.max() == 15
    np.testing.assert_array_equal(
        merged.part_ids,
        parts.fit_part_budget(many[0], many[1], max_parts=16, merge_excess=True),
    )
    strict = inference.Repairer(
        rep.model, rep.params, dataclasses.replace(rep.budgets, merge_excess=False)
    )
    with pytest.raises(ValueError, match="max_parts=16"):
        strict.repair([many])
    with pytest.raises(TypeError, match="PartedObject"):
        rep.repair(["chair.obj"])
    pb = stack_batches(
        [pad_parts(pts, np.repeat([0, 1], 50), max_parts=4, points_per_part=8, seed=0)]
    )
    with pytest.raises(ValueError, match="budgets"):
        rep.predict_poses(pb)


def test_corrupt_and_mismatched_checkpoints(checkpoint, tmp_path):
    path = checkpoint[0]
    with pytest.raises(ckpt.CheckpointError, match="no repair checkpoint"):
        ckpt.load_checkpoint(tmp_path / "nothing")
    # Truncated parameter files.
    broken = tmp_path / "broken"
    shutil.copytree(path, broken)
    for f in (broken / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 64:
            f.write_bytes(f.read_bytes()[:32])
    with pytest.raises(ckpt.CheckpointError, match="params"):
        ckpt.load_checkpoint(broken)
    # A config that does not match the stored parameters.
    wrong = tmp_path / "wrong"
    shutil.copytree(path, wrong)
    cfg = json.loads((wrong / "config.json").read_text())
    cfg["model"]["kwargs"]["node_dim"] = 24
    (wrong / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ckpt.CheckpointError, match="does not match"):
        ckpt.load_checkpoint(wrong)
    # Another format version.
    cfg["format"] = "something-else"
    (wrong / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ckpt.CheckpointError, match="format"):
        ckpt.load_checkpoint(wrong)
    # Nothing is overwritten.
    with pytest.raises(FileExistsError):
        ckpt.save_checkpoint(path, model_spec=SPEC, params=checkpoint[2], budgets=BUDGETS)


def test_moved_parts_one_applies_only_the_largest_motion(
    checkpoint, repairer, repairer_one, examples
):
    path, ex = checkpoint[0], examples
    t_all, q_all = repairer.predict_poses(ex)
    t, q = repairer_one.predict_poses(ex)
    t_ref, q_ref = repair.keep_one_motion(
        ex.points, ex.point_mask, ex.part_mask, ex.centers, t_all, q_all
    )
    np.testing.assert_allclose(t, t_ref, atol=1e-5)
    np.testing.assert_allclose(q, q_ref, atol=1e-5)
    moved = np.any(t != 0.0, axis=-1) | np.any(q != np.float32([1, 0, 0, 0]), axis=-1)
    assert np.all(moved.sum(-1) >= 1)
    assert np.all(moved.sum(-1) < ex.part_mask.sum(-1))  # the perturbed model moves them all
    assert np.all(np.any(t_all != 0.0, axis=-1).sum(-1) == ex.part_mask.sum(-1))
    with pytest.raises(ValueError, match="moved_parts"):
        inference.Repairer.from_pretrained(path, moved_parts="some")
