"""``Repairer.repair(..., up_axis=)``: a y-up or x-up input gives the z-up repair, turned back."""

import jax
import numpy as np
import pytest

from repair_jax import checkpoint as ckpt
from repair_jax import geometry, objects
from repair_jax.data import shapes
from repair_jax.parts import Budgets
from repair_jax.repair import inference

# 256 points leave a chair's smallest part a segment of < 3 points, held in place (and warned).
pytestmark = pytest.mark.filterwarnings("ignore:repair.*fewer than 3 points:UserWarning")

BUDGETS = Budgets(num_points=256, max_parts=12, points_per_part=24)
SPEC = {
    "class": "PartGraphPose",
    "kwargs": {"feature_dim": 8, "backbone": [8], "node_dim": 8, "hidden": [8]},
}


@pytest.fixture(scope="module")
def repairer(tmp_path_factory):
    model = ckpt.build_model(SPEC)
    params = jax.jit(model.init)(jax.random.key(0), *ckpt.example_inputs(BUDGETS))
    # Random non-zero poses so that turning the frame back is visible in every field.
    rng = np.random.default_rng(1)  # numpy draws: no random-number kernel to compile
    params = jax.tree.map(
        lambda x: x + np.float32(0.1) * rng.standard_normal(x.shape, np.float32), params
    )
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    ckpt.save_checkpoint(path, model_spec=SPEC, params=params, budgets=BUDGETS)
    return inference.Repairer.from_pretrained(path, batch_size=2)


@pytest.mark.parametrize("up_axis", ["x", "y"])
def test_other_up_axis_is_the_z_up_repair_turned_back(repairer, up_axis):
    chair = shapes.generate("chair", 4)
    r = objects.up_axis_matrix(up_axis)
    user = objects.rotated(chair, r.T)  # the same chair as a file with that up axis holds it
    ref = repairer.repair([chair], seed=3)[0]
    got = repairer.repair([user], seed=3, up_axis=up_axis)[0]
    # Sampling, segmentation and the model see the same z-up points up to float32 rounding of
    # coordinates of size <= 1 (a few 1e-7); a tiny random network amplifies that by well under
    # 100, so 1e-4 separates "same repair, turned back" from any wrong turn (errors of order 1).
    tol = dict(atol=1e-4, rtol=0)
    np.testing.assert_array_equal(got.part_ids, ref.part_ids)
    np.testing.assert_allclose(got.points_before @ r.T, ref.points_before, **tol)
    np.testing.assert_allclose(got.points_after @ r.T, ref.points_after, **tol)
    np.testing.assert_allclose(got.centers @ r.T, ref.centers, **tol)
    np.testing.assert_allclose(got.translations @ r.T, ref.translations, **tol)
    # Rotation matrices: R(q_user) = R^T R(q) R.
    m_got = np.asarray(geometry.quat_to_matrix(got.quaternions))
    m_ref = np.asarray(geometry.quat_to_matrix(ref.quaternions))
    np.testing.assert_allclose(r @ m_got @ r.T, m_ref, **tol)
    assert np.abs(ref.translations).max() > 1e-3  # the check above is not on zeros
    np.testing.assert_allclose(got.mesh.vertices @ r.T, ref.mesh.vertices, **tol)


def test_cloud_input_with_up_axis(repairer):
    chair = shapes.generate("chair", 5)
    ref = repairer.repair([chair], seed=1)[0]
    r = objects.up_axis_matrix("y")
    got = repairer.repair([(ref.points_before @ r, ref.part_ids)], up_axis="y")[0]
    direct = repairer.repair([(ref.points_before, ref.part_ids)])[0]
    np.testing.assert_allclose(got.points_after @ r.T, direct.points_after, atol=1e-4, rtol=0)


def test_unknown_up_axis_is_refused_before_any_work(repairer):
    with pytest.raises(ValueError, match="up_axis must be one of 'x', 'y', 'z'"):
        repairer.repair([shapes.generate("chair", 0)], up_axis="-y")
