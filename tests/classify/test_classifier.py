"""The shipped part-graph classifier (``repair_jax.Classifier``): recorded metrics, any frame,
bad input, one compilation per budget.

Tolerance of the recorded probabilities (derived; float32 unit roundoff u = 2**-24). A sum of n
terms computed in another order differs by at most n u sum|terms| (Higham, 2nd ed., eq. 3.5).
The network has L = 10 accumulation stages in sequence (node_in, node, 2 graph layers of 3 each,
head_hidden, head_out), the widest n = 314 (the node features), activations of order 1 after the
standardisation and layers of Lipschitz order 1, so a logit z moves by at most
(L * 314) u * max(1, |z|) =: delta. The softmax moves by at most delta / 2:
dp_i = p_i sum_j p_j (dz_i - dz_j), |.| <= p_i (1 - p_i) 2 delta <= delta / 2, and the ensemble
mean of such probabilities too. The recorded values are rounded to 7 decimals (+5e-8). The
predicted labels are decisions, compared exactly; the test asserts first that no decision lies
within the tolerance (so a reassociation cannot flip one).

The check set's part graphs are frozen in the checkpoint (``check_set.npz``): surface sampling
picks faces by index, and the procedural chairs' triangles come from a boolean engine whose
version changes them (``tests/repair/test_shipped_checkpoints.py``), so only the labels of the
regenerated objects are compared, not their probabilities.
"""

import shutil

import jax
import numpy as np
import pytest
import trimesh

import repair_jax
from repair_jax.checkpoint import CheckpointError
from repair_jax.classify import classifier as clf_lib
from repair_jax.classify import descriptors
from repair_jax.classify.part_features import (
    FeatureSettings,
    moved_object,
    object_graph,
    orient_normals,
    placement_features,
    prepare_input,
)
from repair_jax.data.shapes import generate

U = 2.0**-24
RTOL = 10 * 314 * U
FRAMES = [(1.3, 3.7, (5.0, -2.0, 7.0)), (4.0, 0.31, (-18.0, 3.0, 1.0)), (2.2, 1.0, (0, 0, 0))]


@pytest.fixture(scope="module")
def shipped():
    return repair_jax.Classifier.from_pretrained()


def _tolerance(clf, nodes, adjs):
    """The derived probability tolerance (module docstring) for these graphs."""
    batch = clf_lib.pad_graphs(
        [clf.standardize(x) for x in nodes], adjs, np.zeros(len(nodes)), max_parts=24
    )
    logits = jax.vmap(lambda p: clf.model.apply(p, batch.nodes, batch.adjacency, batch.part_mask))(
        clf.members
    )
    return 0.5 * RTOL * max(1.0, float(np.abs(logits).max())) + 5e-8


@pytest.mark.slow  # the shipped model reproducing its recorded results
def test_shipped_model_reproduces_its_recorded_check_set(shipped):
    check = shipped.config["metrics"]["check_set"]
    nodes, adjs = clf_lib.load_check_set(clf_lib.DEFAULT_CHECKPOINT)
    assert len(nodes) == len(check["labels"]) >= 12
    probs = shipped.predict_graphs(nodes, adjs).mean(1)
    tol = _tolerance(shipped, nodes, adjs)
    recorded = np.asarray(check["probabilities"])
    top2 = np.sort(recorded, axis=1)[:, -2:]
    assert np.all(top2[:, 1] - top2[:, 0] > 2 * tol)  # no decision within the tolerance
    np.testing.assert_allclose(probs, recorded, rtol=0, atol=tol)
    predicted = [shipped.classes[k] for k in probs.argmax(-1)]
    assert predicted == check["predicted"]
    assert np.mean(np.array(predicted) == np.array(check["labels"])) == check["accuracy"]


@pytest.mark.slow  # the shipped model reproducing its recorded results
def test_regenerated_check_objects_get_the_recorded_labels(shipped):
    from experiments.classifier.run import check_objects

    check = shipped.config["metrics"]["check_set"]
    objs = check_objects(check["per_class"])
    assert [o.name for o in objs] == check["names"]
    assert [r.label for r in shipped.predict(objs, seed=0)] == check["predicted"]


def _inputs():
    chair, table, mug = (
        generate("chair", 11, extra_parts=3),
        generate("table", 12),
        generate("mug", 13, extra_parts=1),
    )
    return [chair, table, mug, mug.combined()]  # the last: one mesh, segmented by "crease"


def test_features_are_the_same_in_any_frame():
    """Exactly the same part graphs (segments, VFH, placement, contacts) after a yaw, a scale
    and an offset: the invariance is in the features, not only in the network."""
    settings = FeatureSettings()
    for obj in _inputs():
        base = object_graph(prepare_input(obj, settings, 0), settings)
        for yaw, scale, offset in FRAMES:
            moved = prepare_input(moved_object(obj, yaw, scale, offset), settings, 0)
            nodes, adj = object_graph(moved, settings)
            np.testing.assert_array_equal(adj, base[1])
            np.testing.assert_allclose(nodes, base[0], rtol=0, atol=1e-5)


def test_predictions_are_the_same_in_any_frame(shipped):
    objs = _inputs()
    base = shipped.predict(objs)
    for yaw, scale, offset in FRAMES:
        moved = shipped.predict([moved_object(o, yaw, scale, offset) for o in objs])
        for a, b in zip(base, moved, strict=True):
            assert a.label == b.label and a.unsure == b.unsure
            np.testing.assert_array_equal(a.segments, b.segments)
            for c in shipped.classes:
                assert abs(a.probabilities[c] - b.probabilities[c]) < 1e-4


def test_results_come_back_in_the_input_frame(shipped):
    obj = generate("table", 3)
    yaw, scale, offset = FRAMES[0]
    (r,) = shipped.predict([moved_object(obj, yaw, scale, offset)])
    lo, hi = moved_object(obj, yaw, scale, offset).combined().bounds
    assert np.all(r.points >= lo - 1e-3 * scale) and np.all(r.points <= hi + 1e-3 * scale)
    assert r.segments.shape == (r.points.shape[0],)
    assert sum(r.probabilities.values()) == pytest.approx(1.0, abs=1e-6)


def test_a_y_up_input_gets_the_z_up_prediction(shipped):
    obj = generate("chair", 21)
    to_y_up = repair_jax.objects.up_axis_matrix("y").T  # z-up -> y-up
    y_up = repair_jax.objects.rotated(obj, to_y_up)
    (a,), (b,) = shipped.predict([obj]), shipped.predict([y_up], up_axis="y")
    assert a.label == b.label
    assert abs(a.probabilities["chair"] - b.probabilities["chair"]) < 1e-4


def test_orientation_rule_is_what_keeps_vfh_invariant():
    """Negative control: a vertical wall's normals have ``n_z`` of the order of float32 rounding
    (1e-7), whose sign a turn about z changes at random. VFH's own orientation (flip by the sign
    of n_z) then changes the histogram; :func:`orient_normals` does not."""
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=24)
    pts, face = trimesh.sample.sample_surface(cyl, 600, seed=0)
    n0 = cyl.face_normals[face]
    n1 = n0.copy()
    wall = np.abs(n0[:, 2]) < 1e-6
    n1[wall, 2] = np.random.default_rng(0).choice([-1e-7, 1e-7], wall.sum())
    own = np.abs(descriptors.vfh(pts, n0) - descriptors.vfh(pts, n1)).max()
    ours = np.abs(
        descriptors.vfh(pts, orient_normals(pts, n0), orient_normals=False)
        - descriptors.vfh(pts, orient_normals(pts, n1), orient_normals=False)
    ).max()
    assert wall.sum() > 300
    assert ours == 0 and own > 10  # a sub-histogram sums to 100


def test_placement_features_of_a_known_layout():
    # two boxes of points: a low wide slab (z 0-0.2) and a thin post above it (z 0.2-1)
    rng = np.random.default_rng(0)
    slab = rng.uniform([-1, -0.5, 0], [1, 0.5, 0.2], (300, 3))
    post = rng.uniform([0.9, -0.05, 0.2], [1.0, 0.05, 1.0], (100, 3))
    pts = np.concatenate([slab, post])
    ids = np.r_[np.zeros(300, int), np.ones(100, int)]
    f = placement_features(pts, ids)
    assert f.shape == (2, 6)
    height = np.ptp(pts[:, 2])
    np.testing.assert_allclose(f[:, 5], [0.75, 0.25])
    assert f[0, 3] == pytest.approx(np.ptp(slab[:, 0]) / height, rel=0.02)  # long slab axis
    assert f[1, 0] == pytest.approx((post[:, 2].mean() - pts[:, 2].min()) / height)


def test_bad_inputs_name_the_problem(shipped):
    cloud = (np.zeros((10, 3), np.float32), np.zeros(10, int))
    with pytest.raises(ValueError, match="empty list"):
        shipped.predict([])
    with pytest.raises(ValueError, match="bare"):
        shipped.predict(cloud)
    with pytest.raises(ValueError, match="single object"):
        shipped.predict(generate("mug", 1))
    nan = (np.full((10, 3), np.nan, np.float32), np.zeros(10, int))
    with pytest.raises(ValueError, match=r"object 0: .*NaN"):
        shipped.predict([nan])
    with pytest.raises(ValueError, match=r"object 1: a cloud must be"):
        shipped.predict([cloud, (np.zeros((10, 2)), np.zeros(10, int))])
    with pytest.raises(ValueError, match="no mesh for segmentation"):
        shipped.predict([cloud], segmentation="crease")
    with pytest.raises(ValueError, match="segmentation must be one of"):
        shipped.predict([generate("mug", 1)], segmentation="magic")
    with pytest.raises(TypeError, match="got str"):
        shipped.predict(["chair.obj"])
    with pytest.raises(ValueError, match="no faces"):
        shipped.predict([trimesh.Trimesh()])
    with pytest.raises(ValueError, match="batch_size"):
        repair_jax.Classifier.from_pretrained(batch_size=0)


def test_bad_checkpoints_are_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="no classifier checkpoint"):
        repair_jax.Classifier.from_pretrained(tmp_path / "nothing")
    copy = tmp_path / "copy"
    shutil.copytree(clf_lib.resolve_classifier(clf_lib.DEFAULT_CHECKPOINT), copy)
    victim = max(
        (p for p in (copy / "params").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size
    )
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 1
    victim.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="sha256 differs"):
        repair_jax.Classifier.from_pretrained(copy)


def test_one_compilation_per_budget(shipped):
    nodes, adjs = clf_lib.load_check_set(clf_lib.DEFAULT_CHECKPOINT)
    clf = clf_lib.Classifier(
        shipped.model,
        shipped.members,
        shipped.normalizer,
        shipped.classes,
        shipped.settings,
        batch_size=4,
    )
    a = clf.predict_graphs(nodes[:3], adjs[:3])  # one padded chunk
    b = clf.predict_graphs(nodes[:9], adjs[:9])  # three chunks, the last padded
    assert clf.compilations == 1
    np.testing.assert_allclose(a, b[:3], rtol=0, atol=1e-6)  # padding changes nothing
    other = clf_lib.Classifier(
        shipped.model,
        shipped.members,
        shipped.normalizer,
        shipped.classes,
        shipped.settings,
        batch_size=8,
    )
    other.predict_graphs(nodes, adjs)
    other.predict_graphs(nodes[:1], adjs[:1])
    assert other.compilations == 1 and clf.compilations == 1


def test_the_unsure_rule(shipped):
    m = shipped.ensemble_size
    segs = np.array([0, 1, 1])
    sure = np.tile([0.9, 0.05, 0.05], (m, 1))
    assert not shipped._result(sure, segs, np.zeros((3, 3))).unsure
    low = np.tile([0.6, 0.3, 0.1], (m, 1))
    assert shipped._result(low, segs, np.zeros((3, 3))).unsure
    split = sure.copy()
    split[0] = [0.1, 0.85, 0.05]  # one member disagrees
    assert shipped._result(split, segs, np.zeros((3, 3))).unsure
    assert shipped._result(sure, np.zeros(3, int), np.zeros((3, 3))).unsure  # one segment


def test_shipped_checkpoints_stay_small():
    root = clf_lib.SHIPPED_DIR
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    assert size < 1.5e6, size


def test_a_mesh_left_in_one_segment_falls_back_to_coacd(monkeypatch):
    """``auto`` on a one-part mesh: the recommended backend first; only if that gives a single
    segment (no part graph), :data:`ONE_SEGMENT_FALLBACK`. Given parts and explicit backends never
    fall back."""
    from repair_jax.classify import part_features as pf

    calls = []

    def fake_segment(obj, points, *, method, config=None, gt_part_ids=None):
        calls.append(method)
        if method == "gt":
            return np.asarray(gt_part_ids)
        two = (np.arange(len(points)) % 2).astype(np.int32)
        return two if method == "coacd" else np.zeros(len(points), np.int32)

    monkeypatch.setattr(pf, "segment", fake_segment)
    mesh = trimesh.creation.box()
    settings = FeatureSettings(num_points=64)
    prep = prepare_input(mesh, settings, 0)
    assert calls == ["crease", pf.ONE_SEGMENT_FALLBACK] and prep.segment_ids.max() == 1
    for segmentation, expected in (("crease", ["crease"]), ("given", ["gt"])):
        calls.clear()
        prep = prepare_input(mesh, settings, 0, segmentation=segmentation)
        assert calls == expected and prep.segment_ids.max() == 0
    calls.clear()
    prepare_input(generate("table", 12), settings, 0)  # its own parts: no backend at all
    assert calls == ["gt"]
