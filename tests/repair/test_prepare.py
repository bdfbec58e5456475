"""One preparation: Repairer and the evaluation path see the same tensors and give the same
poses for every segmentation backend; unknown backends are errors before any work."""

import jax
import numpy as np
import pytest

from repair_jax import repair
from repair_jax.checkpoint import build_model, example_inputs
from repair_jax.data import shapes
from repair_jax.data.damage import DamageConfig
from repair_jax.parts import Budgets
from repair_jax.repair.refine import refined_predictor

BUDGETS = Budgets(num_points=512, max_parts=16, points_per_part=32)
SPEC = {
    "class": "PartGraphPose",
    "kwargs": {"feature_dim": 16, "backbone": [16], "node_dim": 16, "hidden": [16]},
}


@pytest.fixture(scope="module")
def repairer():
    model = build_model(SPEC)
    params = jax.jit(model.init)(jax.random.key(0), *example_inputs(BUDGETS))
    rng = np.random.default_rng(1)  # numpy draws: no random-number kernel to compile
    params = jax.tree.map(
        lambda x: x + np.float32(0.05) * rng.standard_normal(x.shape, np.float32), params
    )
    return repair.Repairer(model, params, BUDGETS, batch_size=2, refine=2)


@pytest.fixture(scope="module")
def model_apply(repairer):
    """``model.apply`` jitted once for the module (the experiment's evaluation is jitted too)."""
    return jax.jit(repairer.model.apply)


@pytest.fixture(scope="module")
def table():
    return shapes.generate("table", 2)


@pytest.mark.parametrize("segmentation", ["gt", "coacd", "crease", "auto"])
def test_repairer_and_evaluation_give_the_same_poses(repairer, model_apply, table, segmentation):
    seed = 5
    # The evaluation path: the test protocol's example, predicted through repair.evaluate as the
    # experiment does (model.apply on model_inputs, chunked).
    example = repair.make_repair_example(table, seed, budgets=BUDGETS, segmentation=segmentation)
    batch = repair.stack([example])
    seen = []

    def predict(chunk):
        t, q = model_apply(repairer.params, *repair.model_inputs(chunk))
        seen.append((np.asarray(t), np.asarray(q)))
        return t, q

    # Both refine (repair_jax.repair.refine) by the repairer's passes: the first call's poses
    # are recorded (seen[0]), then the refined ones come back (the refinement asks again).
    refined = refined_predictor(predict, BUDGETS, passes=repairer.refine, moved_parts="all")
    got = []
    repair.evaluate(lambda chunk: got.append(refined(chunk)) or got[-1], batch, 1)
    assert repairer.refine > 0 and len(seen) == 1 + repairer.refine
    t_eval, q_eval = got[0]
    # Repairer on the same damaged object (its sampled, damaged cloud and damaged meshes).
    sample, _ = repair.damaged_sample(
        table, seed, num_points=BUDGETS.num_points, damage=DamageConfig()
    )
    result = repairer.repair([sample], segmentation=segmentation, seed=seed)[0]
    k = int(example.part_mask.sum())
    assert result.translations.shape == (k, 3)
    np.testing.assert_allclose(result.translations, t_eval[0, :k], rtol=0, atol=1e-6)
    np.testing.assert_allclose(result.quaternions, q_eval[0, :k], rtol=0, atol=1e-6)
    # Same segments: the repairer's per-point ids reproduce the example's padded parts.
    np.testing.assert_allclose(result.centers, example.centers[:k], atol=1e-6)


def test_auto_runs_the_recommended_backend_and_crease_is_not_coacd(table):
    from repair_jax import segment

    sample, _ = repair.damaged_sample(table, 5, num_points=BUDGETS.num_points)
    auto = repair.segment_points(sample, "auto")
    named = repair.segment_points(sample, segment.recommended_method("table"))
    np.testing.assert_array_equal(auto, named)
    crease = repair.segment_points(sample, "crease")
    direct = segment.segment(sample.source, sample.points, method="crease")
    np.testing.assert_array_equal(crease, direct)


def test_unknown_segmentation_is_a_value_error_before_any_work(repairer, table, monkeypatch):
    from repair_jax.data import sampling

    def no_sampling(*args, **kwargs):
        raise AssertionError("sampled before the segmentation name was checked")

    monkeypatch.setattr(sampling, "sample_surface_points", no_sampling)
    with pytest.raises(ValueError, match="'gt', 'coacd', 'crease', 'auto'.*'bogus'"):
        repairer.repair([table], segmentation="bogus")
    with pytest.raises(ValueError, match="bogus"):
        repair.make_repair_example(table, 0, budgets=BUDGETS, segmentation="bogus")


def test_meshes_need_an_automatic_backend_and_clouds_need_gt(repairer, table):
    with pytest.raises(ValueError, match="no ground-truth parts"):
        repairer.repair([table.combined()], segmentation="gt")
    pts = np.random.default_rng(0).normal(size=(100, 3))
    with pytest.raises(ValueError, match="already segmented"):
        repairer.repair([(pts, np.repeat([0, 1], 50))], segmentation="crease")
