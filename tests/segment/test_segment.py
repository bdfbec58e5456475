"""Tests for repair_jax.segment: ARI, the gt backend, CoACD on small objects, merging helpers."""

import numpy as np
import pytest
import trimesh

from repair_jax import segment
from repair_jax.objects import PartedObject


def test_ari_hand_computed():
    # Contingency [[2, 1], [0, 2]]: sum C(n_ij, 2) = 1 + 0 + 0 + 1 = 2; rows (3, 2) -> 3 + 1 = 4;
    # cols (2, 3) -> 1 + 3 = 4; C(5, 2) = 10; expected = 4 * 4 / 10 = 1.6; max = 4.
    # ARI = (2 - 1.6) / (4 - 1.6) = 1/6.
    true = np.array([0, 0, 0, 1, 1])
    pred = np.array([0, 0, 1, 1, 1])
    assert segment.adjusted_rand_index(true, pred) == pytest.approx(1.0 / 6.0)
    assert segment.adjusted_rand_index(pred, true) == pytest.approx(1.0 / 6.0)


def test_ari_identity_permutation_and_disagreement():
    a = np.array([0, 0, 1, 1, 2, 2])
    assert segment.adjusted_rand_index(a, a) == 1.0
    assert segment.adjusted_rand_index(a, np.array([5, 5, 9, 9, 7, 7])) == 1.0
    # Pairs split across every cluster: index 0, below chance.
    assert segment.adjusted_rand_index([0, 0, 1, 1], [0, 1, 0, 1]) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="differ in length"):
        segment.adjusted_rand_index([0, 1], [0])


def test_gt_backend_relabels_contiguous():
    pts = np.random.default_rng(0).normal(size=(6, 3))
    ids = segment.segment(None, pts, method="gt", gt_part_ids=np.array([4, 4, 9, 2, 9, 2]))
    np.testing.assert_array_equal(ids, [1, 1, 2, 0, 2, 0])
    assert ids.dtype == np.int32
    with pytest.raises(ValueError, match="needs gt_part_ids"):
        segment.segment(None, pts, method="gt")
    with pytest.raises(ValueError, match="unknown method"):
        segment.segment(None, pts, method="acd", gt_part_ids=np.zeros(6, int))
    with pytest.raises(ValueError, match="NaN"):
        segment.segment(None, np.full((4, 3), np.nan), method="gt", gt_part_ids=np.zeros(4, int))


def _stacked_boxes():
    """A wide flat slab with a narrow tall box standing on it (an L-free 'T' of two parts)."""
    slab = trimesh.creation.box(extents=[1.0, 1.0, 0.1])
    post = trimesh.creation.box(extents=[0.2, 0.2, 0.6])
    post.apply_translation([0, 0, 0.35])
    obj = PartedObject("table", ("slab", "post"), (slab, post), "two-boxes")
    pts, ids = [], []
    for i, m in enumerate(obj.meshes):
        p, _ = trimesh.sample.sample_surface(m, 600, seed=i)
        pts.append(p)
        ids.append(np.full(600, i))
    return obj, np.concatenate(pts), np.concatenate(ids)


@pytest.fixture(scope="module")
def two_boxes():
    obj, pts, gt = _stacked_boxes()
    return obj, pts, gt, segment.segment(obj, pts, method="coacd")


def test_coacd_two_stacked_boxes(two_boxes):
    obj, pts, gt, ids = two_boxes
    assert ids.shape == (len(pts),) and ids.dtype == np.int32
    np.testing.assert_array_equal(np.unique(ids), np.arange(ids.max() + 1))
    assert ids.max() + 1 == 2
    # Points on the hidden contact face (the post's bottom, the slab's top under it) are
    # ambiguous; every other point must be right.
    hidden = (np.abs(pts[:, 2] - 0.05) < 1e-6) & np.all(np.abs(pts[:, :2]) <= 0.1 + 1e-6, axis=1)
    assert segment.adjusted_rand_index(gt[~hidden], ids[~hidden]) > 0.99


def test_coacd_baseline_settings_also_run(two_boxes):
    from experiments.segmentation.run import BASELINE_CONFIG

    obj, pts, gt, _ = two_boxes
    ids = segment.segment(obj, pts, method="coacd", config=BASELINE_CONFIG)
    assert segment.adjusted_rand_index(gt, ids) > 0.85


def test_crease_planes_of_stacked_boxes(two_boxes):
    obj, *_ = two_boxes
    walls = segment.crease_planes(segment.union_mesh(obj))
    # The only wall: the top of the slab (z = 0.05), facing up, where the post stands.
    assert walls.count == 1
    np.testing.assert_allclose(walls.planes[0], [0, 0, 1, -0.05], atol=1e-6)


def test_assign_points_to_hulls_and_drop_small():
    big = trimesh.creation.box(extents=[1, 1, 1]).vertices
    small = big * 0.1 + [2, 0, 0]
    pts = np.array([[0, 0, 0], [0.4, 0, 0], [2, 0, 0], [0.6, 0, 0]])
    np.testing.assert_array_equal(segment.assign_points(pts, [big, small]), [0, 0, 1, 0])
    # With at least 2 points per hull, the small hull goes and its point joins the big one.
    np.testing.assert_array_equal(segment.assign_points(pts, [big, small], min_points=2), 0)


def test_merge_smooth_neighbours_respects_creases():
    ids = np.array([0, 0, 1, 1, 2, 2])
    pairs = np.array([[1, 2], [3, 4]])
    concave = np.array([False, True])
    out = segment.merge_smooth_neighbours(ids, pairs, concave, max_concave_fraction=0.1)
    np.testing.assert_array_equal(out, [0, 0, 0, 0, 1, 1])


@pytest.mark.parametrize("method", ["bogus", "acd", "GT", ""])
def test_unknown_method_lists_the_valid_ones(method):
    obj, pts, _ = _stacked_boxes()
    with pytest.raises(ValueError, match="unknown method") as err:
        segment.segment(obj, pts, method=method)
    for name in segment.METHODS:
        assert repr(name) in str(err.value)
    assert segment.METHODS == ("gt", "coacd", "crease", "auto")


def test_bad_meshes():
    box = trimesh.creation.box()
    bad = trimesh.Trimesh(box.vertices * np.nan, box.faces, process=False)
    with pytest.raises(ValueError, match="non-finite"):
        segment.union_mesh([box, bad])
    with pytest.raises(ValueError, match="empty"):
        segment.union_mesh([trimesh.Trimesh()])


def test_config_for_classes():
    assert segment.config_for("mug").split_creases is False
    assert segment.config_for("chair") == segment.CLASS_CONFIGS["chair"]
    assert segment.config_for(None) == segment.CoacdConfig()
    assert segment.config_for("sofa") == segment.CoacdConfig()
    assert segment.crease_config_for("chair").sheet_ratio is not None
    assert segment.crease_config_for("mug") == segment.CreaseConfig(revolved_handles=True)
    assert segment.crease_config_for("table") == segment.CreaseConfig()
    assert segment.recommended_method("chair") == "crease"


def test_split_concave_components():
    ids = np.zeros(4, int)
    pairs = np.array([[0, 1], [1, 2], [2, 3]])
    concave = np.array([False, True, False])
    out = segment.split_concave_components(ids, pairs, concave, min_points=2)
    np.testing.assert_array_equal(out, [0, 0, 1, 1])
    # Pieces smaller than min_points stay with their segment.
    out = segment.split_concave_components(ids, pairs, concave, min_points=3)
    np.testing.assert_array_equal(out, [0, 0, 0, 0])


# ------------------------------------------------------------------------------------------
# Crease backend


def _on_union(obj, pts):
    """Which of ``pts`` lie on the union's surface (not on a face hidden inside another part)."""
    mesh = segment.union_mesh(obj)
    dist, _ = segment.nearest_faces(mesh, pts, candidates=32)
    return dist < 1e-6


def test_crease_two_glued_boxes_exact():
    obj, pts, gt = _stacked_boxes()
    ids = segment.segment(obj, pts, method="crease")
    assert ids.dtype == np.int32 and ids.max() + 1 == 2
    # Hidden: the post's bottom and the slab's top under it (the same square, z = 0.05).
    visible = ~(np.isclose(pts[:, 2], 0.05) & np.all(np.abs(pts[:, :2]) <= 0.1 + 1e-6, axis=1))
    assert (~visible).sum() > 10 and np.all(_on_union(obj, pts) == visible)
    assert segment.adjusted_rand_index(gt[visible], ids[visible]) == 1.0
    # A config of the wrong backend is refused.
    with pytest.raises(ValueError, match="needs a CreaseConfig"):
        segment.segment(obj, pts, method="crease", config=segment.CoacdConfig())


def _candidate_miss_probability(mesh, points, own_faces, *, samples, candidates):
    """Probability that none of the ``candidates`` nearest of ``samples`` dense surface samples
    of ``points: [N, 3]`` lies on ``own_faces: [F] bool`` (see the test below). ``[N]``."""
    from scipy.spatial import cKDTree

    reference_factor = 20
    ref, ref_face = trimesh.sample.sample_surface(mesh, samples * reference_factor, seed=12345)
    per_ball = candidates * reference_factor
    _, nearest = cKDTree(ref).query(points, k=per_ball)
    p = own_faces[ref_face[nearest]].mean(axis=1)
    p_low = np.maximum(p - 5 * np.sqrt(p * (1 - p) / per_ball), 0.0)
    return (1 - p_low) ** candidates


def test_crease_hidden_points_follow_their_plane():
    # The post reaches into the slab: its side faces inside the slab are hidden and must go to
    # the post (they continue the post's visible sides), not to the slab they are inside.
    slab = trimesh.creation.box(extents=[1.0, 1.0, 0.1])
    post = trimesh.creation.box(extents=[0.2, 0.2, 0.67])
    post.apply_translation([0, 0, 0.315])  # z from -0.02 to 0.65
    obj = PartedObject("table", ("slab", "post"), (slab, post), "embedded")
    p, _ = trimesh.sample.sample_surface(post, 3000, seed=0)
    q, _ = trimesh.sample.sample_surface(slab, 1000, seed=1)
    pts, gt = np.concatenate([p, q]), np.repeat([1, 0], [3000, 1000])
    ids = segment.segment(obj, pts, method="crease")
    side = np.isclose(np.max(np.abs(pts[:, :2]), axis=1), 0.1) & (pts[:, 2] < 0.045) & (gt == 1)
    # Which hidden side points are checked (this test failed on other machines, issue 11).
    # nearest_faces gives a hidden point the candidate face whose plane passes closest, among the
    # faces under its 128 nearest of 20000 dense surface samples. Once a post face is a
    # candidate the decision is far from a tie: the post's plane is ~1e-17 (rounding) plus
    # 1e-3 * distance (< 1e-4) away, the slab's planes at least 0.05 - z > 0.005; float64 over
    # 3-term dot products of coordinates <= 1 errs by ~3 * 2.2e-16 * 1, 13 orders below that.
    # Not robust is whether a post face is a candidate at all: a point deep in the slab is 0.07
    # from the post's visible side but 0.03 from the slab's underside, and its first post sample
    # ranks about 105..135 among its neighbours, around the cut at 128. Which of these points
    # miss depends on the dense samples, so on the union's triangulation and face order: the
    # same geometry with its faces permuted misses 0 to 5 of them (2 with manifold3d 4.0 here).
    # So the check set is the side points whose miss has probability below 1e-9. The dense
    # samples are i.i.d. uniform over the surface area: when a fraction p of the surface in the
    # ball holding a point's 128 nearest samples belongs to the post, P(miss) = (1 - p)^128.
    # p is measured on a 20x denser sample and lowered by 5 standard errors first.
    mesh, config = segment.union_mesh(obj), segment.crease_config_for("table")
    comp = segment.crease_face_segments(mesh, config)
    post_faces = comp == comp[np.argmax(mesh.triangles_center[:, 2])]
    miss = _candidate_miss_probability(
        mesh, pts[side], post_faces, samples=config.samples, candidates=config.hidden_candidates
    )
    checked = np.flatnonzero(side)[miss < 1e-9]
    assert checked.size > 100  # of 266; the ones left out are below z = 0.012
    post_id = np.bincount(ids[(gt == 1) & (pts[:, 2] > 0.1)]).argmax()
    assert np.all(ids[checked] == post_id)
    # Hidden slab points (its top inside the post) are as near to the slab's visible top as to
    # the post's side: p ~ 1/2, P(miss) ~ 2^-128, so every slab point is checked.
    assert np.all(ids[gt == 0] != post_id)


def test_crease_mug_body_and_handle():
    from repair_jax.data import sampling, shapes

    obj = shapes.generate("mug", 3)
    pts, gt = sampling.sample_surface_points(obj, 2048, 0)
    ids = segment.segment(obj, pts, method="crease")
    assert ids.max() + 1 == 2  # the inner floor rejoins the body
    visible = _on_union(obj, pts)
    assert segment.adjusted_rand_index(gt[visible], ids[visible]) > 0.98
    assert segment.segment(obj, pts, method="auto").tolist() == ids.tolist()


def test_crease_deterministic_chair():
    from repair_jax.data import sampling, shapes

    obj = shapes.generate("chair", 11)
    pts, gt = sampling.sample_surface_points(obj, 1024, 0)
    a = segment.segment(obj, pts, method="crease")
    b = segment.segment(obj, pts, method="crease")
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.unique(a), np.arange(a.max() + 1))
    assert segment.adjusted_rand_index(gt, a) > 0.8


def test_merge_pocket_floors_box_with_pocket():
    block = trimesh.creation.box(extents=[1.0, 1.0, 0.4])
    cutter = trimesh.creation.box(extents=[0.6, 0.6, 0.4])
    cutter.apply_translation([0, 0, 0.1])  # pocket from z = -0.1 up through the top
    mesh = trimesh.boolean.difference([block, cutter], engine="manifold")
    comp = segment.crease_components(mesh, min_angle_deg=40.0)
    floor = np.isclose(mesh.triangles_center[:, 2], -0.1)
    assert comp.max() + 1 == 2 and len(np.unique(comp[floor])) == 1
    assert np.all(segment.merge_pocket_floors(mesh, comp) == 0)


def test_merge_sheet_components_chair_back_frame():
    slab = trimesh.creation.box(extents=[1.0, 1.0, 0.1])
    pieces = [slab]
    for x in (-0.4, 0.4):  # posts standing in the slab, tops inside the rail
        post = trimesh.creation.box(extents=[0.06, 0.05, 0.6])
        post.apply_translation([x, -0.45, 0.3])
        pieces.append(post)
    rail = trimesh.creation.box(extents=[0.9, 0.04, 0.1])
    rail.apply_translation([0, -0.45, 0.58])
    pieces.append(rail)
    mesh = trimesh.boolean.union(pieces, engine="manifold")
    comp = segment.crease_components(mesh, min_angle_deg=40.0)
    assert comp.max() + 1 == 4  # slab, two posts, rail
    merged = segment.merge_sheet_components(mesh, comp, ratio=1.6, ground_margin=0.02)
    assert merged.max() + 1 == 2  # slab, back frame
    # The slab (on the ground) kept apart from the frame.
    low = mesh.triangles_center[:, 2] < 0.0
    assert len(np.unique(merged[low])) == 1 and not np.all(merged == merged[low][0])


def test_segment_parts_of_one_mesh_are_its_crease_segments():
    """A slab and a post united into ONE mesh (parts unknown) come back as two part meshes:
    together exactly the union's faces, each the faces of one crease segment (points sampled on
    a part all get one segment id, a different one per part), in the input's frame also when
    the input is y-up; CoACD (points, not faces) is refused."""
    from repair_jax.data import sampling
    from repair_jax.objects import rotated_mesh, up_axis_matrix

    obj, _, _ = _stacked_boxes()
    one = segment.union_mesh(obj)  # one piece: what a user's single-mesh file gives
    parts = segment.segment_parts(one, label="table")
    assert parts.num_parts == 2 and parts.label == "table"
    assert sum(len(m.faces) for m in parts.meshes) == len(one.faces)
    assert sum(m.area for m in parts.meshes) == pytest.approx(one.area, rel=1e-9)
    pts, ids = sampling.sample_surface_points(parts, 512, 0)
    seg = segment.segment(one, pts, method="crease")
    assert segment.adjusted_rand_index(ids, seg) == 1.0
    extents = sorted(tuple(np.round(m.extents, 6)) for m in parts.meshes)
    assert extents != [extents[0]] * 2  # a slab and a post, not two halves of one shape
    # y-up: the same two parts, turned back into the input's frame.
    to_y = up_axis_matrix("y").T  # z-up -> y-up
    y_up = segment.segment_parts(rotated_mesh(one, to_y), up_axis="y", label="table")
    assert y_up.num_parts == 2
    by_area = lambda o: sorted(o.meshes, key=lambda m: m.area)  # noqa: E731
    for a, b in zip(by_area(parts), by_area(y_up), strict=True):
        np.testing.assert_allclose(b.bounds, rotated_mesh(a, to_y).bounds, atol=1e-9)
    with pytest.raises(ValueError, match="does not group faces"):
        segment.segment_parts(one, method="coacd")
    with pytest.raises(ValueError, match="needs a CreaseConfig"):
        segment.segment_parts(one, config=segment.CoacdConfig())
