"""Mesh loaders: user files (scenes, OBJ groups, single meshes), ShapeNet and PartNet fixtures."""

import json
import os

import numpy as np
import pytest
import trimesh

from repair_jax.data import meshio, shapes


def _write_obj_groups(path, names, meshes):
    lines, offset = [], 0
    for name, mesh in zip(names, meshes, strict=True):
        lines.append(f"g {name}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
        lines += [f"f {a + 1 + offset} {b + 1 + offset} {c + 1 + offset}" for a, b, c in mesh.faces]
        offset += len(mesh.vertices)
    path.write_text("\n".join(lines) + "\n")


def _total_area(obj):
    return sum(m.area for m in obj.meshes)


def test_glb_scene_round_trip(tmp_path):
    obj = shapes.generate("chair", 11)
    scene = trimesh.Scene()
    for name, mesh in zip(obj.part_names, obj.meshes, strict=True):
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    path = tmp_path / "chair.glb"
    scene.export(path)
    back = meshio.load_mesh_parts(path, label="chair")
    assert back.num_parts == obj.num_parts and set(back.part_names) == set(obj.part_names)
    assert back.label == "chair" and back.name == str(path)
    assert _total_area(back) == pytest.approx(_total_area(obj), rel=1e-5)
    parts = dict(zip(back.part_names, back.meshes, strict=True))
    for name, mesh in zip(obj.part_names, obj.meshes, strict=True):
        np.testing.assert_allclose(parts[name].bounds, mesh.bounds, atol=1e-6)


def test_obj_groups_round_trip(tmp_path):
    obj = shapes.generate("table", 6)
    path = tmp_path / "table.obj"
    _write_obj_groups(path, obj.part_names, obj.meshes)
    back = meshio.load_mesh_parts(path)
    assert back.num_parts == obj.num_parts and set(back.part_names) == set(obj.part_names)
    assert _total_area(back) == pytest.approx(_total_area(obj), rel=1e-6)
    for mesh in back.meshes:
        assert mesh.is_watertight  # vertices merged back


def test_obj_two_groups(tmp_path):
    a = trimesh.creation.box()
    b = trimesh.creation.icosphere(subdivisions=1)
    b.apply_translation((3, 0, 0))
    path = tmp_path / "two.obj"
    _write_obj_groups(path, ("seat", "leg"), (a, b))
    obj = meshio.load_mesh_parts(path)
    assert sorted(obj.part_names) == ["leg", "seat"]
    parts = dict(zip(obj.part_names, obj.meshes, strict=True))
    assert parts["seat"].area == pytest.approx(6.0)
    assert parts["leg"].area == pytest.approx(b.area)


def test_scene_graph_transforms_applied(tmp_path):
    box = trimesh.creation.box()
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="a", geom_name="box")
    scene.add_geometry(
        box,
        node_name="b",
        geom_name="box",
        transform=trimesh.transformations.translation_matrix((0, 0, 5)),
    )
    path = tmp_path / "two.glb"
    scene.export(path)
    obj = meshio.load_mesh_parts(path)
    zs = sorted(float(m.bounds[0, 2]) for m in obj.meshes)
    assert obj.num_parts == 2 and zs == pytest.approx([-0.5, 4.5])


@pytest.mark.parametrize("ext", ["ply", "stl", "off", "obj"])
def test_single_mesh_formats(tmp_path, ext):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    path = tmp_path / f"ball.{ext}"
    mesh.export(path)
    obj = meshio.load_mesh_parts(path, label="ball")
    assert obj.num_parts == 1 and obj.label == "ball"
    assert obj.meshes[0].area == pytest.approx(mesh.area, rel=1e-5)
    assert obj.meshes[0].is_watertight


def test_up_axis_and_normalize(tmp_path):
    tall_in_y = trimesh.creation.box(extents=(1.0, 4.0, 2.0))
    path = tmp_path / "tall.stl"
    tall_in_y.export(path)
    obj = meshio.load_mesh_parts(path, up_axis="y", normalize=True)
    expected = [[-0.125, -0.25, 0], [0.125, 0.25, 1]]  # x 1/4, old z 2/4 -> -y, old y 4/4 -> z
    np.testing.assert_allclose(obj.meshes[0].bounds, expected, atol=1e-7)
    tall_in_x = trimesh.creation.box(extents=(4.0, 1.0, 2.0))
    tall_in_x.export(path)
    obj = meshio.load_mesh_parts(path, up_axis="x", normalize=True)
    expected = [[-0.25, -0.125, 0], [0.25, 0.125, 1]]  # (x, y, z) -> (-z, y, x): old z 2/4 -> x
    np.testing.assert_allclose(obj.meshes[0].bounds, expected, atol=1e-7)
    with pytest.raises(ValueError, match="up_axis") as info:
        meshio.load_mesh_parts(path, up_axis="w")
    assert "tall.stl" in str(info.value)
    with pytest.raises(ValueError, match="parts"):
        meshio.load_mesh_parts(path, parts="pieces")


def test_shapenet_folder_v1_and_v2(tmp_path):
    synset = meshio.SHAPENET_SYNSETS["chair"]
    tall_in_y = trimesh.creation.box(extents=(1.0, 3.0, 1.0))
    v2 = tmp_path / synset / "b_model" / "models"
    v2.mkdir(parents=True)
    tall_in_y.export(v2 / "model_normalized.obj")
    v1 = tmp_path / synset / "a_model"
    v1.mkdir(parents=True)
    trimesh.creation.icosphere().export(v1 / "model.obj")
    (tmp_path / synset / "c_empty").mkdir()  # a folder without a model is skipped
    objs = meshio.load_shapenet_folder(tmp_path, synset_or_label="chair")
    assert [os.path.basename(os.path.dirname(o.name)) for o in objs] == ["a_model", "models"]
    assert all(o.label == "chair" and o.part_names == ("object",) for o in objs)
    box = objs[1].meshes[0]
    np.testing.assert_allclose(box.bounds[1] - box.bounds[0], [1 / 3, 1 / 3, 1], atol=1e-7)  # z-up
    assert len(meshio.load_shapenet_folder(tmp_path, synset_or_label=synset, limit=1)) == 1
    with pytest.raises(FileNotFoundError, match="mug"):
        meshio.load_shapenet_folder(tmp_path, synset_or_label="mug")
    # A broken model raises (naming it) or is skipped on request.
    broken = tmp_path / synset / "d_broken"
    broken.mkdir()
    (broken / "model.obj").write_text("not a mesh\n")
    with pytest.raises(ValueError, match="d_broken"):
        meshio.load_shapenet_folder(tmp_path, synset_or_label="chair")
    assert (
        len(meshio.load_shapenet_folder(tmp_path, synset_or_label="chair", skip_errors=True)) == 2
    )


def _partnet_fixture(root):
    objs = root / "objs"
    objs.mkdir(parents=True)
    meshes = {}
    for i in range(4):
        m = trimesh.creation.box(extents=(0.2, 0.2, 0.2 + 0.1 * i))
        m.apply_translation((i, 0, 0))
        m.export(objs / f"new-{i}.obj")
        meshes[f"new-{i}"] = m
    tree = [
        {
            "name": "chair",
            "id": 0,
            "objs": ["new-0", "new-1", "new-2", "new-3"],
            "children": [
                {"name": "chair_back", "id": 1, "objs": ["new-0"]},
                {
                    "name": "chair_base",
                    "id": 2,
                    "objs": ["new-1", "new-2", "new-3"],
                    "children": [
                        {"name": "leg", "id": 3, "objs": ["new-1"], "children": []},
                        {"name": "leg", "id": 4, "objs": ["new-2", "new-3"]},
                    ],
                },
            ],
        }
    ]
    (root / "result.json").write_text(json.dumps(tree))
    return meshes


def test_partnet_leaves_become_parts(tmp_path):
    meshes = _partnet_fixture(tmp_path)
    obj = meshio.load_partnet_object(tmp_path, normalize=False)
    assert obj.label == "chair"
    assert obj.part_names == ("chair_back", "leg_0", "leg_1")
    areas = [m.area for m in obj.meshes]
    expected = [
        meshes["new-0"].area,
        meshes["new-1"].area,
        meshes["new-2"].area + meshes["new-3"].area,
    ]
    np.testing.assert_allclose(areas, expected, rtol=1e-6)
    (tmp_path / "meta.json").write_text(json.dumps({"model_cat": "Chair"}))
    normed = meshio.load_partnet_object(tmp_path)
    assert normed.label == "chair"
    assert normed.combined().bounds[0, 2] == pytest.approx(0.0, abs=1e-9)


def test_partnet_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="result.json"):
        meshio.load_partnet_object(tmp_path)
    (tmp_path / "result.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        meshio.load_partnet_object(tmp_path)
    (tmp_path / "result.json").write_text(json.dumps([{"name": "chair", "children": []}]))
    with pytest.raises(ValueError, match="no leaf part lists any obj"):
        meshio.load_partnet_object(tmp_path)


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("text.obj", "hello world\n", "not a mesh"),
        ("junk.stl", "garbage\n", "not a mesh"),
        ("empty.off", "", "not a"),
        ("nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "not finite"),
        ("line.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "zero surface area"),
        (
            "points.ply",
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n0 0 0\n1 1 1\n",
            "no triangle geometry",
        ),
    ],
)
def test_bad_files(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        meshio.load_mesh_parts(path)
    assert name in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        meshio.load_mesh_parts(tmp_path / "nope.obj")
