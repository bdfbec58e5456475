"""experiments.real_meshes: the manifest's checks, the segmentation score, the repair scores and
the moved frame against hand-made cases, and (slow) the command end to end on OBJ files the test
writes itself."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from experiments.real_meshes import cli, manifest, report, run
from experiments.real_meshes.presets import PRESETS, RealMeshConfig
from repair_jax import geometry, repair
from repair_jax.objects import PartedObject
from repair_jax.parts import Budgets


def _box_lines(lo, hi, first: int) -> list[str]:
    """OBJ ``v``/``f`` lines of a closed, outward-wound box from ``lo`` to ``hi`` whose vertices
    are numbered from ``first`` (1-based)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation((lo + hi) / 2)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in box.vertices]
    lines += [f"f {a + first} {b + first} {c + first}" for a, b, c in box.faces]
    return lines


def _write_obj(path, boxes, groups=None) -> None:
    """An OBJ of axis-aligned boxes ``[(lo, hi), ...]`` (one ``g`` group each if ``groups``)."""
    lines, first = [], 1
    for k, (lo, hi) in enumerate(boxes):
        if groups:
            lines.append(f"g {groups[k]}")
        lines += _box_lines(lo, hi, first)
        first += 8
    path.write_text("\n".join(lines) + "\n")


def _dataset(tmp_path, entries, files):
    """A real-mesh folder: ``files`` ({relative path: boxes or text}) and the manifest."""
    for rel, content in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str):
            path.write_text(content)
        else:
            _write_obj(path, *content)
    (tmp_path / "manifest.json").write_text(json.dumps(entries))
    return tmp_path


# A y-up "table": a top slab and one leg (two separate boxes, two groups).
TABLE = ([((-0.5, 0.7, -0.3), (0.5, 0.8, 0.3)), ((-0.05, 0.0, -0.05), (0.05, 0.7, 0.05))],)
TABLE_GROUPS = (TABLE[0], ["top", "leg"])
MUG = ([((0.0, 0.0, 0.0), (1.0, 2.0, 1.0))],)  # one piece: unknown parts


def test_read_manifest_lists_every_problem_by_entry_and_field(tmp_path):
    entries = [
        {"name": "ok", "file": "a.obj", "class": "table", "up_axis": "y", "parts": "groups"},
        {
            "name": "nofile",
            "file": "missing.obj",
            "class": "chair",
            "up_axis": "y",
            "parts": "none",
        },
        {"name": "sofa", "file": "a.obj", "class": "sofa", "up_axis": "y", "parts": "none"},
        {"name": "up", "file": "a.obj", "class": "mug", "up_axis": "w", "parts": "none"},
        {"name": "fl", "class": "chair", "up_axis": "z", "parts": "files", "files": []},
        {"name": "ok", "file": "a.obj", "class": "mug", "up_axis": "z", "parts": "none"},
        {"name": "x", "file": "a.obj", "class": "mug", "up_axis": "z", "parts": "none", "fr": 1},
    ]
    data = _dataset(tmp_path, entries, {"a.obj": MUG})
    with pytest.raises(manifest.ManifestError) as info:
        manifest.read_manifest(data)
    text = str(info.value)
    assert "6 problem(s)" in text
    assert "entry 1 ('nofile'): field 'file': 'missing.obj': no such file" in text
    assert "entry 2 ('sofa'): field 'class': 'sofa' is not one of" in text
    assert "entry 3 ('up'): field 'up_axis': 'w' is not one of" in text
    assert "entry 4 ('fl'): field 'files' must be a non-empty list" in text
    assert "name 'ok' is used by 2 entries" in text
    assert "entry 6 ('x'): unknown field(s) ['fr']" in text
    assert "entry 0" not in text  # the valid entry is not blamed
    with pytest.raises(manifest.ManifestError, match="no such file"):
        manifest.read_manifest(tmp_path / "elsewhere")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(manifest.ManifestError, match="not valid JSON"):
        manifest.read_manifest(data)


def test_read_manifest_resolves_paths_and_keeps_the_optional_fields(tmp_path):
    entries = [
        {"name": "t", "file": "t/t.obj", "class": "table", "up_axis": "y", "parts": "groups",
         "front": "+z", "source": "made by the test"},
        {"name": "c", "files": ["c/a.obj", "c/b.obj"], "class": "chair", "up_axis": "z",
         "parts": "files"},
    ]  # fmt: skip
    data = _dataset(tmp_path, entries, {"t/t.obj": MUG, "c/a.obj": MUG, "c/b.obj": MUG})
    t, c = manifest.read_manifest(data)
    assert t == manifest.ManifestEntry(
        "t", "table", "y", "groups", (str(tmp_path / "t/t.obj"),), "made by the test", "+z"
    )
    assert c.files == (str(tmp_path / "c/a.obj"), str(tmp_path / "c/b.obj")) and c.front == ""


def test_cli_refuses_a_bad_manifest_before_any_work(tmp_path, capsys):
    entries = [{"name": "m", "file": "m.obj", "class": "cup", "up_axis": "y", "parts": "none"}]
    data = _dataset(tmp_path / "d", entries, {"m.obj": MUG})
    with pytest.raises(SystemExit) as info:
        cli.parse_args(["--data", str(data), "--out", str(tmp_path / "out")])
    assert info.value.code == 2
    assert "entry 0 ('m'): field 'class': 'cup'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["sofa=chairs"], "--checkpoint 'sofa=chairs': expected CLASS=CHECKPOINT"),
        (["chair"], "--checkpoint 'chair': expected CLASS=CHECKPOINT"),
        (["chair=tables", "chair=mugs"], "class 'chair' given twice"),
        (["chair=/no/such/folder"], "no repair checkpoint at"),
    ],
)
def test_cli_refuses_a_bad_checkpoint_flag_before_any_work(tmp_path, capsys, flags, message):
    entries = [{"name": "m", "file": "m.obj", "class": "mug", "up_axis": "y", "parts": "none"}]
    data = _dataset(tmp_path / "d", entries, {"m.obj": MUG})
    argv = ["--data", str(data), "--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as info:
        cli.parse_args(argv + [x for f in flags for x in ("--checkpoint", f)])
    assert info.value.code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


def test_checkpoint_flag_replaces_the_class_checkpoint_and_keeps_the_others(tmp_path):
    entries = [{"name": "m", "file": "m.obj", "class": "mug", "up_axis": "y", "parts": "none"}]
    data = _dataset(tmp_path / "d", entries, {"m.obj": MUG})
    argv = ["--data", str(data), "--out", str(tmp_path / "out")]
    args = cli.parse_args(argv + ["--checkpoint", "mug=tables", "--checkpoint", "chair=mugs"])
    assert args.checkpoints == (("chair", "mugs"), ("mug", "tables"))
    repairers = run._Repairers(checkpoints=dict(args.checkpoints))
    assert repairers.checkpoints == {"chair": "mugs", "table": "tables", "mug": "tables"}
    # What is loaded for a class is the named checkpoint: the mug repairer holds tables' weights.
    got, want = repairers["mug"], repair.Repairer.from_pretrained("tables")
    for a, b in zip(jax.tree.leaves(got.params), jax.tree.leaves(want.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    words = report._checkpoint_words({"checkpoints": args.checkpoints})
    assert words == "shipped checkpoint, except (chair: `mugs`, mug: `tables`)"
    assert report._checkpoint_words({}) == "shipped checkpoint"


def test_facing_prior_flag_reaches_the_repairers(tmp_path):
    """``--facing-prior handle`` is what every class's repairer is loaded with; without it each
    checkpoint's recorded prior (the shipped ``chairs``: ``top``)."""
    entries = [{"name": "m", "file": "m.obj", "class": "mug", "up_axis": "y", "parts": "none"}]
    data = _dataset(tmp_path / "d", entries, {"m.obj": MUG})
    argv = ["--data", str(data), "--out", str(tmp_path / "out")]
    for flags, want in (([], "top"), (["--facing-prior", "handle"], "handle")):
        args = cli.parse_args(argv + flags)
        repairers = run._Repairers(facing_prior=args.facing_prior)
        assert repairers["chair"].facing_prior == want
    with pytest.raises(SystemExit):
        cli.parse_args(argv + ["--facing-prior", "back"])


def test_one_motion_flag_reaches_the_repairers(tmp_path):
    """``--one-motion`` is what every class's repairer is loaded with; without it each
    checkpoint's recorded choice (the shipped ``chairs``: the model's own poses)."""
    entries = [{"name": "m", "file": "m.obj", "class": "mug", "up_axis": "y", "parts": "none"}]
    data = _dataset(tmp_path / "d", entries, {"m.obj": MUG})
    argv = ["--data", str(data), "--out", str(tmp_path / "out")]
    for flags, want in (([], "own"), (["--one-motion", "relative"], "relative")):
        args = cli.parse_args(argv + flags)
        repairers = run._Repairers(one_motion=args.one_motion)
        assert repairers["chair"].one_motion == want
    with pytest.raises(SystemExit):
        cli.parse_args(argv + ["--one-motion", "rest"])


def test_segmentation_score_of_the_parts_themselves_is_ari_one():
    gt = np.repeat([0, 1, 2], 20)
    relabelled = np.repeat([5, 3, 9], 20)  # the same partition under other names
    assert run.segmentation_score(gt, relabelled) == {"ari": 1.0, "segments": 3}
    merged = np.repeat([0, 0, 1], 20)
    # Pairs: C(60, 2) = 1770; together in gt 3 C(20, 2) = 570, in merged C(40, 2) + C(20, 2) =
    # 970, in both 570: expected index e = 570 * 970 / 1770,
    # ARI = (570 - e) / ((570 + 970) / 2 - e).
    e = 570 * 970 / 1770
    assert run.segmentation_score(gt, merged)["ari"] == pytest.approx((570 - e) / (770 - e))
    assert run.segmentation_score(None, merged) == {"ari": None, "segments": 2}


def test_segmentation_scores_record_a_backend_error_and_go_on(monkeypatch):
    calls = []

    def fake(obj, points, *, method):
        calls.append((method, obj.num_parts, obj.label))
        if method == "coacd":
            raise ValueError("Not all meshes are volumes!")
        return np.zeros(len(points), np.int32)

    monkeypatch.setattr(run.segment, "segment", fake)
    pts = np.zeros((10, 3), np.float32)
    boxes = tuple(trimesh.creation.box(bounds=[[k, 0, 0], [k + 0.5, 1, 1]]) for k in range(2))
    two_parts = PartedObject("table", ("a", "b"), boxes, "two")
    scores, labels = run.segmentation_scores(two_parts, pts, np.zeros(10, int), ("coacd", "crease"))
    # The backends get the object as one mesh (its parts not handed over), with its class.
    assert calls == [("coacd", 1, "table"), ("crease", 1, "table")]
    assert scores["coacd"]["error"] == "ValueError: Not all meshes are volumes!"
    assert scores["coacd"]["ari"] is None and labels["coacd"] is None
    assert scores["crease"]["segments"] == 1 and scores["crease"]["error"] is None


def _two_part_batch(shift=(0.3, 0.0, 0.0)) -> tuple[repair.RepairBatch, np.ndarray]:
    """One hand-made example: part 0 a 4x4 grid at z=0, part 1 the same grid at z=1 moved by
    ``shift`` (its target is where it was); 16 points per part, a padded third slot. Returns the
    example and part 1's true repair translation."""
    g = np.stack(np.meshgrid(np.linspace(0, 0.3, 4), np.linspace(0, 0.3, 4)), -1).reshape(16, 2)
    flat = np.concatenate([g, np.zeros((16, 1))], 1)
    target = np.zeros((3, 16, 3), np.float32)
    target[0], target[1] = flat, flat + (0.0, 0.0, 1.0)
    points = target.copy()
    points[1] += np.float32(shift)
    point_mask = np.zeros((3, 16), bool)
    point_mask[:2] = True
    part_mask = np.array([True, True, False])
    centers = np.zeros((3, 3), np.float32)
    centers[:2] = points[:2].mean(1)
    adjacency = np.zeros((3, 3), bool)
    adjacency[0, 1] = adjacency[1, 0] = True
    batch = repair.RepairBatch(points, target, point_mask, part_mask, centers, adjacency)
    return batch, -np.asarray(shift, np.float32)


def _identity(p=3):
    return np.zeros((p, 3), np.float32), np.tile(np.float32([1, 0, 0, 0]), (p, 1))


def test_frame_scores_count_placed_and_kept_parts_on_a_hand_made_case():
    batch, fix = _two_part_batch()
    stacked = repair.stack([batch, batch])
    t, q = _identity()
    good = t.copy()
    good[1] = fix  # the true repair of part 1
    bad = good.copy()
    # Also moves the untouched part 0 by 0.5 along x: its grid (x = 0, 0.1, 0.2, 0.3) lands at
    # 0.5..0.8, nearest distances 0.2..0.5, Chamfer 2 * (0.04 + 0.09 + 0.16 + 0.25) / 4 = 0.27.
    bad[0] = (0.5, 0.0, 0.0)
    s = run.frame_scores(stacked, np.stack([good, bad]), np.stack([q, q]))
    assert s["moved_success"] == [1.0, 1.0]
    assert s["untouched_success"] == [1.0, 0.0]
    # Unrepaired, the damage (0.3 along x) leaves part 1 at Chamfer 2 * (0 + 0.01 + 0.04 + 0.09) / 4
    # = 0.07 > 0.01: the identity fails.
    assert s["identity_moved_success"] == [0.0, 0.0]
    assert s["cd_after"][0] == pytest.approx(0.0, abs=1e-10)
    # Shifted by half the grid step (0.05), every nearest distance is 0.05: Chamfer 0.005 < 0.01.
    small, _ = _two_part_batch(shift=(0.05, 0.0, 0.0))
    s = run.frame_scores(repair.stack([small, small]), np.stack([t, t]), np.stack([q, q]))
    assert s["identity_moved_success"] == [1.0, 1.0]  # (batches of 2 throughout: one compile)
    both = run.frame_scores(stacked, np.stack([good, t]), np.stack([q, q]))
    summary = report._frame_summary([{"loaded": both}], "loaded")
    assert (summary["examples"], summary["placed"], summary["untouched_kept"]) == (2, 0.5, 1.0)


def test_misses_tell_an_imprecise_repair_from_another_part_moved():
    """The damaged part 1 repaired exactly (placed), half-way (imprecise), not at all (nothing
    moved), and part 0 moved instead (other part, named by the object's part names)."""
    batch, fix = _two_part_batch()
    t, q = _identity()
    exact, half, other = t.copy(), t.copy(), t.copy()
    exact[1], half[1], other[0] = fix, fix / 2, (0.0, 0.0, 0.5)
    poses = np.stack([exact, half, t, other])
    s = run.frame_scores(repair.stack(4 * [batch]), poses, np.stack(4 * [q]))
    assert s["damaged_segment"] == [1, 1, 1, 1]
    assert s["moved_segment"] == [1, 1, None, 0]
    assert s["moved_success"] == [1.0, 0.0, 0.0, 0.0]
    rep = {"loaded": s, "segment_names": ["seat", "leg_0"]}
    m = report.misses(rep, "loaded")
    assert m == {"other_part": 1, "imprecise": 1, "nothing_moved": 1, "pairs": {"leg_0 -> seat": 1}}
    assert report._misses_cell(m) == "1 imprecise, 1 nothing moved, 1 other part (leg_0 -> seat 1)"
    assert report.misses({"loaded": _scores(1.0)}, "loaded") == {}  # a run without attribution


def test_moved_frame_round_trip_equals_mapping_the_points_back():
    batch, _ = _two_part_batch()
    yaw, scale, offset = 1.1, 3.7, np.array([4.0, -12.0, 7.5])
    moved = run.to_moved_frame(batch, yaw, scale, offset, Budgets(adjacency="full"))
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    fwd = lambda x: scale * x @ rot.T + offset  # noqa: E731
    back = lambda y: (y - offset) @ rot / scale  # noqa: E731
    np.testing.assert_allclose(moved.points[:2], fwd(batch.points[:2]), atol=1e-4)
    assert not moved.points[2].any() and not moved.centers[2].any()  # padding stays 0
    np.testing.assert_allclose(moved.centers[:2], moved.points[:2].mean(1), atol=1e-4)
    assert (moved.adjacency == batch.adjacency).all()
    # Any pose predicted in the moved frame, applied there and mapped back by the inverse
    # similarity, equals the mapped-back pose applied in the loaded frame.
    t = np.float32([[0.2, -1.0, 0.4], [3.0, 0.5, -2.0], [0, 0, 0]])
    q = np.asarray(
        geometry.quat_normalize(
            jnp.float32([[0.9, 0.1, -0.3, 0.2], [0.5, 0.5, 0.1, -0.7], [1, 0, 0, 0]])
        )
    )
    in_moved = geometry.apply_pose_about(moved.points, moved.centers, t, q)
    tb, qb = run.poses_to_loaded_frame(t, q, yaw, scale)
    in_loaded = geometry.apply_pose_about(batch.points, batch.centers, tb, qb)
    np.testing.assert_allclose(back(np.asarray(in_moved)[:2]), np.asarray(in_loaded)[:2], atol=1e-4)


def test_moved_frames_are_seeded_and_span_the_configured_ranges():
    cfg = RealMeshConfig()
    frames = [run.moved_frame(s, cfg) for s in range(300)]
    assert run.moved_frame(7, cfg)[1] == frames[7][1]
    scales = np.array([f[1] for f in frames])
    offsets = np.array([np.linalg.norm(f[2]) for f in frames])
    assert scales.min() >= 0.3 and scales.max() <= 5.0
    # Log-uniform: about half the scales below the geometric mean sqrt(0.3 * 5) = 1.22.
    assert abs(np.mean(scales < np.sqrt(1.5)) - 0.5) < 0.1
    assert offsets.max() <= 20.0 and offsets.max() > 18.0


def test_presets_are_small_and_default():
    smoke, default = PRESETS["smoke"](), PRESETS["default"]()
    assert (smoke.methods, smoke.seeds) == (("crease",), 1)
    assert (default.num_points, default.seeds) == (2048, 5)
    assert set(default.methods) == {"crease", "coacd", "auto"}


def test_load_entry_parts_from_components_and_from_files(tmp_path):
    entries = [
        {"name": "t", "file": "t.obj", "class": "table", "up_axis": "y", "parts": "none"},
        {"name": "c", "files": ["a.obj", "b.obj"], "class": "chair", "up_axis": "z",
         "parts": "files"},
    ]  # fmt: skip
    half = [((0, 0, 0), (1, 1, 1)), ((0, 0, 1), (1, 1, 2))]  # two boxes of file b, touching
    files = {"t.obj": TABLE, "a.obj": ([((0, 0, 2), (1, 1, 4))],), "b.obj": (half,)}
    t, c = manifest.read_manifest(_dataset(tmp_path, entries, files))
    obj, reports, mode = manifest.load_entry(t)
    assert (obj.num_parts, mode, obj.name, len(reports)) == (2, "components", "t", 1)
    obj, reports, mode = manifest.load_entry(c)
    assert (obj.num_parts, mode, obj.part_names, len(reports)) == (2, "files", ("a", "b"), 2)
    lo = np.min([m.bounds[0] for m in obj.meshes], 0)
    hi = np.max([m.bounds[1] for m in obj.meshes], 0)
    np.testing.assert_allclose(hi - lo, [0.25, 0.25, 1.0], atol=1e-9)  # normalised together
    assert lo[2] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
def test_main_runs_the_smoke_preset_with_a_failure_row(tmp_path):
    entries = [
        {"name": "table2", "file": "t/table.obj", "class": "table", "up_axis": "y",
         "parts": "groups", "front": "+z"},
        {"name": "mug1", "file": "m/mug.obj", "class": "mug", "up_axis": "y", "parts": "none"},
        {"name": "broken", "file": "b.obj", "class": "chair", "up_axis": "z", "parts": "none"},
    ]  # fmt: skip
    files = {"t/table.obj": TABLE_GROUPS, "m/mug.obj": MUG, "b.obj": "f 1 2 3\n"}
    data = _dataset(tmp_path / "data", entries, files)
    out = tmp_path / "out"
    results = cli.main(["--data", str(data), "--out", str(out), "--preset", "smoke"])
    rows = {r["name"]: r for r in results["objects"]}
    assert rows["broken"]["error"] and rows["broken"]["parts"] is None
    assert rows["table2"]["parts"] == 2 and rows["table2"]["front"] == "+z"
    seg = rows["table2"]["segmentation"]["crease"]
    assert seg["error"] is None and seg["segments"] >= 1 and seg["ari"] is not None
    rep = rows["table2"]["repair"]
    assert rep["seeds"] == [0] and len(rep["loaded"]["moved_success"]) == 1
    assert len(rep["moved"]["moved_success"]) == 1 and len(rep["moved_frames"]) == 1
    assert rows["mug1"]["known_parts"] is False and "repair" not in rows["mug1"]
    assert rows["mug1"]["segmentation"]["crease"]["ari"] is None
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"]["repair"]["table"]["loaded"]["examples"] == 1
    assert on_disk["machine"] and on_disk["command"].startswith("python -m experiments.real_meshes")
    md = (out / "results.md").read_text()
    assert "| broken | chair |" in md and "**FAILED**" in md
    assert (out / "table2.png").is_file() and (out / "mug1.png").is_file()
    assert not (out / "broken.png").exists()


def _scores(placed: float) -> dict:
    keys = ("moved_success", "identity_moved_success", "untouched_success", "cd_before", "cd_after")
    return {k: [placed if k == "moved_success" else 0.5] for k in keys}


def test_a_one_piece_object_is_repaired_on_its_segments_and_reported_apart():
    """A slab and a post as ONE mesh get the repair protocol on their two crease segments (the
    row says so), a plain box (one segment) and ``segmented_parts=None`` get none, and the
    summary pools the segmented object apart from the objects whose parts were known."""
    slab = trimesh.creation.box(extents=[1.0, 1.0, 0.1])
    post = trimesh.creation.box(extents=[0.2, 0.2, 0.6])
    post.apply_translation([0, 0, 0.35])
    one = trimesh.boolean.union([slab, post], engine="manifold")
    obj = PartedObject("table", ("piece_0",), (one,), "one-piece")
    config = PRESETS["default"]()
    row = {}
    parts = run._segmented(obj, row, config)
    assert parts.num_parts == 2 and parts.label == "table"
    assert row == {"segmented_parts": {"error": None, "parts": 2}, "repair_parts": "crease"}
    box = PartedObject("table", ("piece_0",), (slab,), "box")
    row = {}
    assert run._segmented(box, row, config) is None and "repair_parts" not in row
    row = {}
    off = dataclasses.replace(config, segmented_parts=None)
    assert run._segmented(obj, row, off) is None and row == {}
    rows = [
        {"name": "a", "class": "table", "error": None, "repair": {"loaded": _scores(1.0)}},
        {"name": "b", "class": "table", "error": None, "repair": {"loaded": _scores(0.0)},
         "repair_parts": "crease"},
    ]  # fmt: skip
    summary = report.summarise({"objects": rows, "config": {"methods": []}})
    assert set(summary["repair"]) == {"table", "table, crease segments"}
    assert summary["repair"]["table"]["loaded"]["placed"] == 1.0
    assert summary["repair"]["table, crease segments"]["loaded"]["placed"] == 0.0
