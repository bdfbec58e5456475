"""The vectorised feature path of the classifier gives *bitwise* the part graphs, and so exactly
the predictions, of the straightforward path it replaced (kept here as the reference: one
segment at a time through :func:`repair_jax.classify.descriptors.vfh`, trimesh copies of the
meshes for sampling, one einsum per segment for the cloud normals).

Why bitwise and not a tolerance: VFH bins points by ``floor``, so a rounding difference of one
ulp can move a point to the next bin and the histogram by ``100 / n`` (a whole count), which the
network sees; equal bits rule that out, and equal graphs give equal probabilities (the same
jitted call on the same padded batch).
"""

import dataclasses
import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import repair_jax
from repair_jax import objects as objects_lib
from repair_jax import parallel
from repair_jax import parts as parts_lib
from repair_jax.classify import descriptors
from repair_jax.classify import part_features as pf
from repair_jax.classify import segment_features as sf
from repair_jax.classify.classifier import DEFAULT_CHECKPOINT, load_check_set
from repair_jax.classify.graph_network import pad_graphs
from repair_jax.classify.graphs import contact_adjacency, split_parts
from repair_jax.data.sampling import _faces, sample_surface_points
from repair_jax.data.shapes import generate

# ---------------------------------------------------------------------------------------------
# The reference: the code before vectorisation, one segment at a time
# ---------------------------------------------------------------------------------------------


def ref_orient_normals(points, normals):
    n = np.asarray(normals, np.float64)
    flat = np.abs(n[:, 2]) < sf.HORIZONTAL_NZ
    n = np.where(flat[:, None], n * [1.0, 1.0, 0.0], n)
    outward = np.sum((points[:, :2] - points[:, :2].mean(0)) * n[:, :2], axis=1)
    key = np.where(flat, outward, n[:, 2])
    return np.where((key < 0)[:, None], -n, n)


def ref_placement(points, segment_ids):
    pts = np.asarray(points, np.float64)
    lo_z, height = pts[:, 2].min(), max(float(np.ptp(pts[:, 2])), 1e-9)
    axis = pts[:, :2].mean(0)
    out = []
    for idx in split_parts(segment_ids):
        q = pts[idx]
        c = q.mean(0)
        xy = q[:, :2] - q[:, :2].mean(0)
        _, vecs = np.linalg.eigh(xy.T @ xy)
        ext = np.sort(np.ptp(xy @ vecs, axis=0))[::-1]
        out.append(
            [
                (c[2] - lo_z) / height,
                np.linalg.norm(c[:2] - axis) / height,
                np.ptp(q[:, 2]) / height,
                ext[0] / height,
                ext[1] / height,
                len(idx) / len(pts),
            ]
        )
    return np.asarray(out, np.float32)


def ref_vfh(points, normals, segment_ids):
    out = []
    for idx in split_parts(segment_ids):
        p = points[idx].astype(np.float64)
        out.append(descriptors.vfh(p, ref_orient_normals(p, normals[idx]), orient_normals=False))
    return np.asarray(out, np.float32)


def ref_estimate_normals(points, segment_ids, neighbours):
    pts = np.asarray(points, np.float64)
    normals = np.tile(np.array([0.0, 0.0, 1.0]), (len(pts), 1))
    for idx in split_parts(segment_ids):
        if len(idx) < 3:
            continue
        _, nb = cKDTree(pts[idx]).query(pts[idx], k=min(int(neighbours), len(idx)))
        q = pts[idx][nb]
        q = q - q.mean(1, keepdims=True)
        _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
        normals[idx] = vecs[:, :, 0]
    return normals.astype(np.float32)


def ref_prepare(obj, settings, seed, rotation=None):
    item = pf._as_parted(obj, "object")
    if isinstance(item, tuple):
        points, ids = item
        points = points.astype(np.float64) if rotation is None else points @ rotation.T
        if len(points) > settings.num_points:
            rng = np.random.default_rng(seed)
            keep = np.sort(rng.choice(len(points), settings.num_points, False))
            points, ids = points[keep], ids[keep]
        scale, shift = pf.standard_frame(points)
        points = ((points - shift) / scale).astype(np.float32)
        ids, normals = np.unique(ids, return_inverse=True)[1], None
    else:
        if rotation is not None:
            item = objects_lib.rotated(item, rotation)
        scale, shift = pf.standard_frame(np.concatenate([m.vertices for m in item.meshes]))
        item = pf._scaled(item, scale, shift)
        points, normals, gt = sample_surface_points(
            item, settings.num_points, seed, with_normals=True
        )
        ids = pf._segment_mesh(item, points, gt, "auto")
    ids = parts_lib.fit_part_budget(points, ids, max_parts=settings.max_parts, merge_excess=True)
    ids = pf.merge_small_segments(points, ids, settings.min_segment_points)
    if normals is None:
        normals = ref_estimate_normals(points, ids, settings.normal_neighbours)
    back = points.astype(np.float64) * scale + shift
    if rotation is not None:
        back = back @ rotation
    return pf.PreparedInput(points, normals, ids.astype(np.int32), back.astype(np.float32))


def ref_graph(prep, settings):
    vfh = ref_vfh(prep.points, prep.normals, prep.segment_ids)
    if settings.vfh_smoothing > 0:  # a step after the descriptors (its own test: test_descriptors)
        vfh = descriptors.smooth_vfh(vfh, settings.vfh_smoothing)
    place = ref_placement(prep.points, prep.segment_ids)
    if len(vfh) == 1:
        adj = np.zeros((1, 1), bool)
    else:
        tol = parts_lib.contact_tolerance(prep.points, settings.contact_factor)
        adj = contact_adjacency(prep.points, prep.segment_ids, tolerance=tol)
    return np.concatenate([vfh, place], axis=1), adj


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------

SETTINGS = pf.FeatureSettings()
Y_UP = objects_lib.up_axis_matrix("y")


def _inputs():
    """Parts, clouds (one larger than the point budget), one mesh (crease), tiny segments."""
    chair = generate("chair", 21, extra_parts=4, variety="real")
    table, mug = generate("table", 22, variety="real"), generate("mug", 23, extra_parts=1)
    cloud = sample_surface_points(chair, 3000, 5)  # subsampled to 2048
    table_cloud = sample_surface_points(table, 1500, 6)
    ids = table_cloud[1].copy()
    ids[:4] = ids.max() + 1  # a 4-point segment: merged away
    ids[4:9] = ids.max() + 1  # and a 5-point one
    return {
        "chair": chair,
        "table": table,
        "mug": mug,
        "chair cloud": cloud,
        "table cloud": (table_cloud[0], ids),
        "one mesh": mug.combined(),
    }


@pytest.fixture(scope="module")
def inputs():
    return _inputs()


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------


def _assert_same_prep(new, ref):
    for field in pf.PreparedInput._fields:
        np.testing.assert_array_equal(getattr(new, field), getattr(ref, field), err_msg=field)


@pytest.mark.parametrize("up", ["z", "y"])
def test_part_graphs_are_bitwise_the_reference(inputs, up):
    rotation = None if up == "z" else Y_UP
    for name, obj in inputs.items():
        if up == "y":  # the same object given y-up
            if isinstance(obj, tuple):
                obj = ((obj[0].astype(np.float64) @ Y_UP).astype(np.float32), obj[1])
            elif isinstance(obj, trimesh.Trimesh):
                continue  # one mesh: crease segmentation, covered z-up
            else:
                obj = objects_lib.rotated(obj, Y_UP.T)
        new = pf.prepare_input(obj, SETTINGS, 3, rotation=rotation)
        ref = ref_prepare(obj, SETTINGS, 3, rotation=rotation)
        _assert_same_prep(new, ref)
        nodes, adj = pf.object_graph(new, SETTINGS)
        ref_nodes, ref_adj = ref_graph(ref, SETTINGS)
        np.testing.assert_array_equal(nodes, ref_nodes, err_msg=name)
        np.testing.assert_array_equal(adj, ref_adj, err_msg=name)
        assert len(nodes) >= 2 or name == "one mesh"


def test_predictions_equal_the_reference_path(inputs):
    shipped = repair_jax.Classifier.from_pretrained()
    objs = list(inputs.values())
    results = shipped.predict(objs, seed=7)
    st = shipped.settings  # the shipped model's (VFH smoothing included)
    graphs = [ref_graph(ref_prepare(o, st, 7 + i), st) for i, o in enumerate(objs)]
    ref = shipped.predict_graphs([g[0] for g in graphs], [g[1] for g in graphs]).mean(1)
    for result, probs in zip(results, ref, strict=True):
        assert result.label == shipped.classes[int(np.argmax(probs))]
        got = np.array([result.probabilities[c] for c in shipped.classes])
        np.testing.assert_array_equal(got, probs.astype(got.dtype))


def _random_cloud(rng, sizes):
    """A cloud with segments of the given sizes: planes, lines and blobs (degenerate normals)."""
    pts, normals, ids = [], [], []
    for k, n in enumerate(sizes):
        kind = k % 3
        p = rng.normal(size=(n, 3)) * ([1.0, 1.0, 0.0] if kind == 0 else 1.0)
        if kind == 1:
            p = np.outer(rng.random(n), rng.normal(size=3))  # a line through the origin
        pts.append(p + rng.normal(size=3) * 3)
        nrm = rng.normal(size=(n, 3))
        nrm[: n // 3, 2] = 0.0  # horizontal normals: the outward rule
        nrm[n // 3 : n // 2, 2] = 1e-6
        normals.append(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
        ids.append(np.full(n, k))
    order = rng.permutation(sum(sizes))  # segments interleaved in the cloud
    return (
        np.concatenate(pts)[order].astype(np.float32),
        np.concatenate(normals)[order].astype(np.float32),
        np.concatenate(ids)[order],
    )


def test_segment_descriptors_are_bitwise_the_one_segment_functions():
    rng = np.random.default_rng(0)
    for sizes in ([3, 4, 5], [300, 7, 1200, 3, 64], [2048], list(rng.integers(3, 400, 24))):
        points, normals, ids = _random_cloud(rng, sizes)
        segs = sf.sort_segments(ids)
        np.testing.assert_array_equal(
            sf.segment_vfh(points, normals, segs), ref_vfh(points, normals, ids)
        )
        np.testing.assert_array_equal(
            sf.segment_placement(points, segs), ref_placement(points, ids)
        )
        np.testing.assert_array_equal(
            pf.estimate_normals(points, ids, 12), ref_estimate_normals(points, ids, 12)
        )


def test_a_segment_without_valid_pairs_has_empty_pair_histograms():
    """All of a segment's points on its centroid's normal line: no Darboux frame (PCL skips the
    pairs); the one-segment VFH gives zeros there, and so must the batched one."""
    line = np.array([[0.0, 0.0, z] for z in (-1.0, 0.0, 1.0)])
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    blob = np.random.default_rng(1).normal(size=(20, 3))
    points = np.concatenate([line, blob + 5]).astype(np.float32)
    normals = np.concatenate([up, blob / np.linalg.norm(blob, axis=1, keepdims=True)])
    ids = np.repeat([0, 1], [3, 20])
    got = sf.segment_vfh(points, normals.astype(np.float32), sf.sort_segments(ids))
    np.testing.assert_array_equal(got, ref_vfh(points, normals.astype(np.float32), ids))
    assert not got[0, : 4 * descriptors.VFH_BINS_F].any() and got[1].sum() == 500


def test_scaled_faces_are_what_sampling_reads_from_the_moved_copy():
    obj = generate("chair", 31, extra_parts=2)
    flat = trimesh.Trimesh(  # a part with a degenerate (zero-area) face: a zero normal
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], [[0, 1, 2], [0, 1, 3]], process=False
    )
    obj = dataclasses.replace(obj, part_names=(*obj.part_names, "flat"), meshes=(*obj.meshes, flat))
    scale, shift = pf.standard_frame(np.concatenate([m.vertices for m in obj.meshes]))
    got = pf._scaled_faces(obj, scale, shift)
    ref = _faces(pf._scaled(obj, scale, shift))
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not got[1][-1].any()  # the degenerate face's normal


def test_scatter_lower_is_einsums_lower_triangle():
    q = np.random.default_rng(2).normal(size=(500, 12, 3))
    q -= q.mean(1, keepdims=True)
    full = np.einsum("nki,nkj->nij", q, q)
    np.testing.assert_array_equal(pf._scatter_lower(q), np.tril(full))
    np.testing.assert_array_equal(np.linalg.eigh(pf._scatter_lower(q))[1], np.linalg.eigh(full)[1])


def test_zero_area_part_is_named():
    obj = generate("mug", 1, extra_parts=1)
    sliver = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    bad = dataclasses.replace(obj, part_names=(*obj.part_names, "x"), meshes=(*obj.meshes, sliver))
    with pytest.raises(ValueError, match=f"object 0: mesh {obj.num_parts} has zero surface area"):
        pf.prepare_input(bad, SETTINGS, 0, what="object 0")


# ---------------------------------------------------------------------------------------------
# Preparation in a pool, the network chunk by chunk as the graphs arrive
# ---------------------------------------------------------------------------------------------


class _ProcessPool:
    """``map`` through the project's worker pool (spawned processes, so every task and result is
    pickled): the process-pool case of ``predict(pool=...)``."""

    def map(self, fn, items):
        return parallel.process_map(fn, items, workers=2)


def _assert_same_results(got, ref):
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        assert (a.label, a.unsure, a.member_labels) == (b.label, b.unsure, b.member_labels)
        assert a.probabilities == b.probabilities  # floats compared exactly
        np.testing.assert_array_equal(a.segments, b.segments)
        np.testing.assert_array_equal(a.points, b.points)


@pytest.mark.parametrize(
    "pool",
    # Spawned processes (each imports jax and the library: about 8 s on 2 cores) are a
    # subprocess run: slow, as the suite's other ones.
    ["threads", pytest.param("processes", marks=pytest.mark.slow)],
)
def test_predictions_in_a_pool_are_bitwise_the_serial_ones(inputs, pool):
    """Threads: z-up and y-up inputs. Processes (every task and result pickled; two spawned
    workers cost about 30 s under load, so one call): z-up."""
    clf = repair_jax.Classifier.from_pretrained(batch_size=4)  # 7 objects: 2 chunks, 1 padded
    objs = [*inputs.values(), objects_lib.rotated(inputs["chair"], Y_UP.T)]
    ups = ("z", "y") if pool == "threads" else ("z",)
    for up in ups:
        items = objs if up == "z" else [objects_lib.rotated(o, Y_UP.T) for o in objs[:3]]
        ref = clf.predict(items, seed=3, up_axis=up)
        if pool == "threads":
            with ThreadPoolExecutor(2) as executor:
                got = clf.predict(items, seed=3, up_axis=up, pool=executor)
        else:
            got = clf.predict(items, seed=3, up_axis=up, pool=_ProcessPool())
        _assert_same_results(got, ref)


def test_a_failing_object_is_named_from_a_pool(inputs):
    clf = repair_jax.Classifier.from_pretrained()
    bad = (np.full((10, 3), np.nan, np.float32), np.zeros(10, int))
    with ThreadPoolExecutor(2) as executor, pytest.raises(ValueError, match="object 1: .*NaN"):
        clf.predict([inputs["mug"], bad], pool=executor)


def test_a_pickled_task_is_light_and_gives_the_same_graph(inputs):
    for name, obj in inputs.items():
        for segmentation in ("auto", "given"):
            if isinstance(obj, tuple | trimesh.Trimesh) and segmentation == "given":
                continue
            task = pf.GraphTask(obj, SETTINGS, 4, segmentation, None, name)
            data = pickle.dumps(task)
            back = pickle.loads(data)
            assert back[1:] == task[1:]
            for a, b in zip(pf.prepared_graph(back), pf.prepared_graph(task), strict=True):
                np.testing.assert_array_equal(a, b, err_msg=f"{name}/{segmentation}")
            if isinstance(obj, objects_lib.PartedObject):  # arrays only, no trimesh caches
                arrays = sum(m.vertices.nbytes + m.faces.nbytes for m in obj.meshes)
                assert len(data) < 1.2 * arrays + 4096 < len(pickle.dumps(obj))
    one_part = objects_lib.PartedObject("mug", ("body",), (inputs["one mesh"],))
    back = pickle.loads(pickle.dumps(pf.GraphTask(one_part, SETTINGS, 0)))
    assert back.obj.meshes[0].__class__ is trimesh.Trimesh  # crease reads the whole mesh


def _one_padded_batch_probabilities(clf, nodes, adjs):
    """The old ``predict_graphs``: every graph padded at once, then cut into chunks."""
    batch = pad_graphs(
        [clf.standardize(x) for x in nodes], adjs, np.zeros(len(nodes), np.int32), max_parts=24
    )
    out = []
    fields = [batch.nodes, batch.adjacency, batch.part_mask]
    for (x, a, pm), real in parts_lib.chunks(fields, clf.batch_size):
        out.append(np.asarray(clf._apply(clf.members, x, a, pm)).transpose(1, 0, 2)[:real])
    return np.concatenate(out)


@pytest.mark.parametrize("batch_size", [1, 3, 16])
def test_chunk_by_chunk_dispatch_equals_one_padded_batch(batch_size):
    clf = repair_jax.Classifier.from_pretrained(batch_size=batch_size)
    nodes, adjs = load_check_set(DEFAULT_CHECKPOINT)
    nodes, adjs = nodes[:7], adjs[:7]
    got = clf.predict_graphs(nodes, adjs)
    np.testing.assert_array_equal(got, _one_padded_batch_probabilities(clf, nodes, adjs))
    assert got.shape == (7, clf.ensemble_size, 3)
    assert clf.compilations == 1  # every chunk, the padded last one too, has one budget
