"""ESF and VFH descriptors: layout, normalisation, invariances, PCL's line tracing, bad input."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from repair_jax.classify import descriptors
from repair_jax.classify.descriptors import (
    ESF_BINS,
    ESF_DIM,
    VFH_BINS_F,
    VFH_DIM,
    VFH_HIST_SUM,
    esf,
    vfh,
)
from repair_jax.data.sampling import sample_surface_points


def sample_points_and_normals(mesh, n, seed):
    """Points and face normals of one mesh (the library's one sampler)."""
    points, normals, _ = sample_surface_points(mesh, n, seed, with_normals=True)
    return points, normals


NUM_SAMPLES = 4000  # ESF triplets in these tests (PCL's 20000 is the default)


@pytest.fixture(scope="module")
def box():
    return sample_points_and_normals(trimesh.creation.box((1.0, 0.5, 0.3)), 1500, seed=0)


@pytest.fixture(scope="module")
def sphere():
    return sample_points_and_normals(trimesh.creation.icosphere(3), 1500, seed=0)


def l1(a, b):
    return float(np.abs(a - b).sum())


def random_rotation(seed):
    return Rotation.random(random_state=seed).as_matrix()


# ---------------------------------------------------------------------------------------------
# ESF
# ---------------------------------------------------------------------------------------------


def test_esf_shape_normalisation(box):
    h = esf(box[0], num_samples=NUM_SAMPLES)
    assert h.shape == (ESF_DIM,) == (640,)
    assert h.dtype == np.float32
    assert np.all(np.isfinite(h)) and np.all(h >= 0)
    assert h.sum() == pytest.approx(1.0, abs=1e-5)
    # A3 histograms only cover angles in [0, pi/2]; every one of the ten blocks gets mass on a
    # box (in, out and mixed lines all occur).
    blocks = h.reshape(10, ESF_BINS).sum(axis=1)
    assert np.all(blocks > 0)


def test_esf_deterministic_by_seed(box):
    a = esf(box[0], seed=3, num_samples=NUM_SAMPLES)
    b = esf(box[0], seed=3, num_samples=NUM_SAMPLES)
    c = esf(box[0], seed=4, num_samples=NUM_SAMPLES)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_esf_invariances_are_small_against_shape_change(box, sphere):
    pts = box[0].astype(np.float64)
    ref = esf(pts, num_samples=NUM_SAMPLES)
    to_sphere = l1(ref, esf(sphere[0], num_samples=NUM_SAMPLES))
    moved = pts @ random_rotation(0).T + np.array([3.0, -2.0, 7.0])
    permuted = pts[np.random.default_rng(0).permutation(len(pts))]
    for other in (moved, 2.5 * pts, permuted):
        d = l1(ref, esf(other, seed=1, num_samples=NUM_SAMPLES))
        assert d < 0.25 * to_sphere, (d, to_sphere)


def _lci_reference(lut, p1, p2):
    """PCL's ``ESFEstimation::lci`` transcribed loop by loop (scalar Python)."""
    act = list(p1)
    d = [p2[i] - p1[i] for i in range(3)]
    inc = [-1 if x < 0 else 1 for x in d]
    lengths = [abs(x) for x in d]
    lx, ly, lz = lengths
    if lx >= ly and lx >= lz:
        main, s1, s2 = 0, 1, 2
    elif ly >= lx and ly >= lz:
        main, s1, s2 = 1, 0, 2
    else:
        main, s1, s2 = 2, 1, 0
    big = lengths[main]
    err1 = 2 * lengths[s1] - big
    err2 = 2 * lengths[s2] - big
    count = occupied = 0
    for _ in range(1, big):
        count += 1
        occupied += int(lut[act[0], act[1], act[2]])
        if err1 > 0:
            act[s1] += inc[s1]
            err1 -= 2 * big
        if err2 > 0:
            act[s2] += inc[s2]
            err2 -= 2 * big
        err1 += 2 * lengths[s1]
        err2 += 2 * lengths[s2]
        act[main] += inc[main]
    count += 1
    occupied += int(lut[act[0], act[1], act[2]])
    if occupied >= count - 1:
        label = 0
    elif occupied <= 7:
        label = 1
    else:
        label = 2
    return label, occupied, count


def test_esf_line_tracing_matches_pcl_lci():
    rng = np.random.default_rng(0)
    lut = rng.random((64, 64, 64)) < 0.7
    start = rng.integers(0, 64, (400, 3))
    end = rng.integers(0, 64, (400, 3))
    end[:20] = start[:20]  # zero-length lines
    end[20:60] = np.clip(start[20:60] + rng.integers(-2, 3, (40, 3)), 0, 63)  # short lines
    label, _, n_in, n_vis = descriptors._esf_trace_lines(lut, start, end, chunk=128)
    for i in range(len(start)):
        assert (label[i], n_in[i], n_vis[i]) == _lci_reference(lut, start[i], end[i]), i


def test_esf_bad_input():
    good = np.random.default_rng(0).standard_normal((50, 3))
    with pytest.raises(ValueError, match="at least 3"):
        esf(good[:2])
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        esf(good[:, :2])
    bad = good.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        esf(bad)
    line = np.linspace(0, 1, 30)[:, None] * np.array([[1.0, 2.0, 3.0]])
    with pytest.raises(ValueError, match="collinear"):
        esf(line, num_samples=100)
    with pytest.raises(ValueError, match="coincide"):
        esf(np.ones((10, 3)))


# ---------------------------------------------------------------------------------------------
# VFH
# ---------------------------------------------------------------------------------------------


def test_vfh_shape_normalisation(box):
    h = vfh(*box)
    assert h.shape == (VFH_DIM,) == (308,)
    assert h.dtype == np.float32
    assert np.all(np.isfinite(h)) and np.all(h >= 0)
    sums = [h[k * VFH_BINS_F : (k + 1) * VFH_BINS_F].sum() for k in range(4)]
    sums.append(h[4 * VFH_BINS_F :].sum())
    np.testing.assert_allclose(sums, VFH_HIST_SUM, rtol=1e-5)


def test_vfh_of_a_plane_facing_the_viewpoint():
    """All normals equal the mean normal: f1 = f2 = f3 = 0 (middle bins), n.d = 1 (last bin)."""
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(-1, 1, (200, 2)), np.zeros((200, 1))], axis=1)
    nrm = np.tile([0.0, 0.0, 1.0], (200, 1))
    h = vfh(pts, nrm)
    for k in range(3):
        block = h[k * VFH_BINS_F : (k + 1) * VFH_BINS_F]
        assert block[VFH_BINS_F // 2] == pytest.approx(VFH_HIST_SUM)
    assert h[-1] == pytest.approx(VFH_HIST_SUM)
    # flipped normals are oriented back towards the viewpoint by default
    np.testing.assert_allclose(vfh(pts, -nrm), h)
    assert vfh(pts, -nrm, orient_normals=False)[4 * VFH_BINS_F] == pytest.approx(VFH_HIST_SUM)


def test_vfh_invariances(box, sphere):
    pts, nrm = box
    ref = vfh(pts, nrm)
    perm = np.random.default_rng(1).permutation(len(pts))
    np.testing.assert_allclose(vfh(pts[perm], nrm[perm]), ref, atol=1e-3)
    # rotation about the viewing axis (+z) and translation leave VFH unchanged
    rz = Rotation.from_euler("z", 0.8).as_matrix()
    moved = vfh(pts @ rz.T + np.array([1.0, 2.0, 3.0]), nrm @ rz.T)
    to_sphere = l1(ref, vfh(*sphere))
    assert l1(ref, moved) < 0.01 * to_sphere
    # with an explicit viewpoint, moving the viewpoint with the cloud changes nothing
    vp = np.array([0.3, -2.0, 4.0])
    r = random_rotation(2)
    a = vfh(pts, nrm, viewpoint=vp)
    b = vfh(pts @ r.T + 1.0, nrm @ r.T, viewpoint=vp @ r.T + 1.0)
    assert l1(a, b) < 0.01 * to_sphere


def test_vfh_bad_input(box):
    pts, nrm = box
    with pytest.raises(ValueError, match="shape of points"):
        vfh(pts, nrm[:-1])
    with pytest.raises(ValueError, match="shape of points"):
        vfh(pts, nrm[:, :2])
    bad = nrm.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        vfh(pts, bad)
    bad = nrm.copy()
    bad[3] = 0.0
    with pytest.raises(ValueError, match="zero length"):
        vfh(pts, bad)
    with pytest.raises(ValueError, match="at least 2"):
        vfh(pts[:1], nrm[:1])
    with pytest.raises(ValueError, match="centroid"):
        vfh(pts, nrm, viewpoint=pts.mean(axis=0))


def test_smooth_vfh_keeps_sums_blurs_a_spike_by_sigma_and_wraps_f1():
    nf, vp = descriptors.VFH_BINS_F, descriptors.VFH_BINS_VP
    rng = np.random.default_rng(0)
    hists = rng.random((3, descriptors.VFH_DIM)).astype(np.float32)
    np.testing.assert_array_equal(descriptors.smooth_vfh(hists, 0.0), hists)
    out = descriptors.smooth_vfh(hists, 1.5)
    blocks = [slice(k * nf, (k + 1) * nf) for k in range(4)] + [slice(4 * nf, None)]
    for b in blocks:  # wrap and reflect both keep each sub-histogram's mass
        np.testing.assert_allclose(out[:, b].sum(1), hists[:, b].sum(1), rtol=1e-5)
    # A spike in the middle of a block: mean kept, variance sigma^2 (f2) and
    # (sigma * vp / nf)^2 (viewpoint), as a gaussian of that width has.
    spike = np.zeros((1, descriptors.VFH_DIM), np.float32)
    spike[0, nf + 22] = 100.0
    spike[0, 4 * nf + 64] = 100.0
    got = descriptors.smooth_vfh(spike, 1.5)[0]
    for start, n, centre, sigma in ((nf, nf, 22, 1.5), (4 * nf, vp, 64, 1.5 * vp / nf)):
        w = got[start : start + n] / got[start : start + n].sum()
        mean = (np.arange(n) * w).sum()
        assert mean == pytest.approx(centre, abs=1e-4)
        assert ((np.arange(n) - mean) ** 2 * w).sum() == pytest.approx(sigma**2, rel=0.02)
    # f1 is an angle: a spike in its last bin spreads into its first bins.
    edge = np.zeros((1, descriptors.VFH_DIM), np.float32)
    edge[0, nf - 1] = 100.0
    got = descriptors.smooth_vfh(edge, 1.5)[0]
    assert got[0] == pytest.approx(got[nf - 2], rel=1e-5) and got[0] > 10
    # Two spikes one bin apart are closer after smoothing (the point of it).
    a, b = np.zeros((2, descriptors.VFH_DIM), np.float32)
    a[4 * nf + 64], b[4 * nf + 67] = 100.0, 100.0
    sa, sb = descriptors.smooth_vfh(np.stack([a, b]), 1.0)
    assert np.linalg.norm(sa - sb) < 0.5 * np.linalg.norm(a - b)
