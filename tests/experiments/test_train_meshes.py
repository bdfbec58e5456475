"""``experiments.repair --train-meshes DIR``: your meshes among the training objects."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from experiments.repair import data as repair_data
from experiments.repair.presets import PRESETS
from repair_jax.data import datasets, shapes


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory):
    """Two chairs (one OBJ file per part), a table (one OBJ with a group per part) and a mug
    of one piece, with their manifest: a folder as a user would write it."""
    root = tmp_path_factory.mktemp("meshes")
    entries = []
    for seed in (3, 4):
        chair = shapes.generate("chair", seed)
        files = []
        for name, mesh in zip(chair.part_names, chair.meshes, strict=True):
            path = root / f"chair{seed}" / f"{name}.obj"
            path.parent.mkdir(exist_ok=True)
            mesh.export(path)
            files.append(str(path.relative_to(root)))
        entries.append(
            {
                "name": f"chair{seed}",
                "files": files,
                "class": "chair",
                "up_axis": "z",
                "parts": "files",
            }
        )
    table = shapes.generate("table", 5)
    lines, offset = [], 1
    for name, mesh in zip(table.part_names, table.meshes, strict=True):
        lines.append(f"g {name}")
        lines += [f"v {x} {y} {z}" for x, y, z in mesh.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in mesh.faces]
        offset += len(mesh.vertices)
    (root / "table.obj").write_text("\n".join(lines) + "\n")
    entries.append(
        {"name": "table", "file": "table.obj", "class": "table", "up_axis": "z", "parts": "groups"}
    )
    mug = shapes.generate("mug", 6)
    mug.meshes[0].export(root / "mug_body.obj")
    entries.append(
        {"name": "mug", "file": "mug_body.obj", "class": "mug", "up_axis": "z", "parts": "none"}
    )
    (root / "manifest.json").write_text(json.dumps(entries))
    return root, {"chair3": shapes.generate("chair", 3), "chair4": shapes.generate("chair", 4)}


def _config(**kw):
    return dataclasses.replace(PRESETS["smoke"], workers=1, train_objects=1, **kw)


def test_the_split_s_meshes_are_stored_as_the_generated_objects_are(mesh_folder, tmp_path):
    root, chairs = mesh_folder
    config = _config(split="chairs", train_meshes=str(root))
    arrays = repair_data.mesh_training_arrays(config)
    assert arrays["label"].tolist() == [0, 0]  # the chairs only
    assert arrays["gt_num_parts"].tolist() == [c.num_parts for c in chairs.values()]
    assert (arrays["object_seed"] == -1).all()  # not generated
    # gt segmentation: each stored segment holds one ground-truth part, as the manifest gave them
    for i, c in enumerate(chairs.values()):
        real = arrays["part_mask"][i]
        assert real.sum() == min(c.num_parts, config.budgets.max_parts)
    both = repair_data.training_arrays(config, tmp_path, progress=False)
    plain = repair_data.training_arrays(_config(split="chairs"), tmp_path, progress=False)
    assert set(both) == set(plain)
    for key, value in both.items():
        np.testing.assert_array_equal(value[:1], plain[key], err_msg=key)
        np.testing.assert_array_equal(value[1:], arrays[key], err_msg=key)
    # the table's parts: its connected pieces (a `groups` entry, as experiments.real_meshes
    # takes it); the one-piece mug has nothing to repair
    tables = repair_data.mesh_training_arrays(_config(split="tables", train_meshes=str(root)))
    assert tables["gt_num_parts"].tolist() == [shapes.generate("table", 5).num_parts]
    with pytest.raises(ValueError, match="no object of class mug with two or more parts"):
        repair_data.mesh_training_arrays(_config(split="mugs", train_meshes=str(root)))


def test_generated_objects_store_as_before():
    """``object_arrays`` stores any object as ``build_object`` stores a generated one: the
    generated object handed to it directly gives the same arrays, but for the generator seed
    that only ``build_object`` knows. (That ``build_object`` stores as it did before
    ``object_arrays`` was factored out of it was checked once against the old code; the cached
    datasets' keys did not change.)"""
    b = dataclasses.replace(PRESETS["smoke"].budgets, adjacency="full")
    gen = datasets.build_object("chairs", 0, 0, "gt", b, False)
    label, obj_seed, extra = datasets.object_spec("chairs", 0, 0, False)
    again = datasets.object_arrays(shapes.generate(label, obj_seed), 0, 0, "gt", b)
    for key, value in gen.items():
        if key != "object_seed":
            np.testing.assert_array_equal(value, again[key], err_msg=key)
    assert int(gen["object_seed"]) == obj_seed and int(again["object_seed"]) == -1


def test_bad_mesh_folders_are_refused_before_any_work(mesh_folder, tmp_path, capsys):
    from experiments.repair import cli

    root, _ = mesh_folder
    for argv, message in (
        ([str(tmp_path)], "manifest.json: no such file"),
        ([str(root), "--split", "mugs"], None),  # a mug entry exists: accepted by the flags
    ):
        try:
            args = cli.parse_args(
                ["--preset", "smoke", "--out", str(tmp_path / "o"), "--train-meshes", *argv]
            )
            assert message is None and args.train_meshes == str(Path(argv[0]).resolve())
        except SystemExit as e:
            assert e.code == 2
            assert message in capsys.readouterr().err
    (tmp_path / "only_mugs").mkdir()
    (tmp_path / "only_mugs" / "m.obj").write_text((root / "mug_body.obj").read_text())
    (tmp_path / "only_mugs" / "manifest.json").write_text(
        json.dumps(
            [{"name": "m", "file": "m.obj", "class": "mug", "up_axis": "z", "parts": "none"}]
        )
    )
    with pytest.raises(SystemExit):
        cli.parse_args(
            [
                "--preset",
                "smoke",
                "--split",
                "chairs",
                "--out",
                str(tmp_path / "o"),
                "--train-meshes",
                str(tmp_path / "only_mugs"),
            ]
        )
    assert "no chair in its manifest (has ['mug'])" in capsys.readouterr().err
