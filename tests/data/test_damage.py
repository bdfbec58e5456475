"""The damage protocol: one part moves rigidly about its centre; the rest stays."""

import numpy as np
import pytest

from repair_jax.data.damage import DamageConfig, damage_points, quat_to_matrix_np


@pytest.fixture
def two_part_cloud():
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(-1, 0, (100, 3)), rng.uniform(0, 1, (60, 3)) + [0, 0, 1]])
    ids = np.repeat([0, 1], [100, 60])
    return pts.astype(np.float32), ids


def test_only_the_chosen_part_moves_rigidly(two_part_cloud):
    pts, ids = two_part_cloud
    out, dmg = damage_points(pts, ids, np.random.default_rng(1), DamageConfig(mode="both"), part=1)
    np.testing.assert_array_equal(out[ids == 0], pts[ids == 0])
    moved, orig = out[ids == 1], pts[ids == 1]
    # Rigid: pairwise distances are kept; and something did move.
    d0 = np.linalg.norm(orig[:, None] - orig[None], axis=-1)
    d1 = np.linalg.norm(moved[:, None] - moved[None], axis=-1)
    np.testing.assert_allclose(d0, d1, atol=1e-5)
    assert np.abs(moved - orig).max() > 1e-3
    # The centre moves by exactly the translation: the rotation is about the part centre.
    np.testing.assert_allclose(moved.mean(0) - orig.mean(0), dmg.translation, atol=1e-5)
    # The homogeneous matrix agrees with the point transform.
    homog = np.c_[orig, np.ones(len(orig))] @ dmg.matrix().T
    np.testing.assert_allclose(homog[:, :3], moved, atol=1e-5)


@pytest.mark.parametrize("mode", ["rotate", "translate"])
def test_modes_and_ranges(two_part_cloud, mode):
    pts, ids = two_part_cloud
    cfg = DamageConfig(
        mode=mode, min_angle_deg=20, max_angle_deg=30, min_translation=0.1, max_translation=0.2
    )
    for seed in range(20):
        _, dmg = damage_points(pts, ids, np.random.default_rng(seed), cfg)
        angle = np.rad2deg(2 * np.arccos(np.clip(abs(dmg.quaternion[0]), 0, 1)))
        length = np.linalg.norm(dmg.translation)
        if mode == "rotate":
            assert 20 - 1e-3 <= angle <= 30 + 1e-3 and length == 0
        else:
            assert angle < 1e-3 and 0.1 - 1e-6 <= length <= 0.2 + 1e-6
        np.testing.assert_allclose(np.linalg.det(quat_to_matrix_np(dmg.quaternion)), 1, atol=1e-6)


def test_deterministic_by_seed(two_part_cloud):
    pts, ids = two_part_cloud
    a, _ = damage_points(pts, ids, np.random.default_rng(7))
    b, _ = damage_points(pts, ids, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_bad_input(two_part_cloud):
    pts, ids = two_part_cloud
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="at least 2"):
        damage_points(pts, np.zeros_like(ids), rng)
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        damage_points(bad, ids, rng)
    with pytest.raises(ValueError, match="part 5"):
        damage_points(pts, ids, rng, part=5)
    with pytest.raises(ValueError, match="mode"):
        DamageConfig(mode="explode")
