"""The OBJ reader (``repair_jax.data.obj``): line forms exporters write, groups, clear errors."""

import numpy as np
import pytest

from repair_jax.data import meshio
from repair_jax.data.obj import read_obj
from tests.data.mesh_fixtures import ObjText, box_corners, signed_volume, write


def _hex_prism(radius=1.0, height=2.0) -> ObjText:
    """Six side quads by positive indices, the two hexagonal caps as n-gons by negative ones."""
    angles = np.pi / 3 * np.arange(6)
    ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])
    text = ObjText().line("o prism")
    text.v(np.column_stack([ring, np.zeros(6)])).v(np.column_stack([ring, np.full(6, height)]))
    for k in range(6):
        a, b = k + 1, (k + 1) % 6 + 1
        text.line(f"f {a} {b} {b + 6} {a + 6}")
    text.line("f " + " ".join(str(k - 12) for k in range(5, -1, -1)))  # bottom, facing down
    text.line("f " + " ".join(str(k - 6) for k in range(6)))  # top, facing up
    return text


def test_negative_indices_and_ngons(tmp_path):
    obj, report = meshio.load_mesh_parts(
        write(tmp_path, "prism.obj", _hex_prism()), return_report=True
    )
    mesh = obj.meshes[0]
    assert len(mesh.faces) == 6 * 2 + 2 * 4  # quads in 2, hexagons in 4 triangles
    # A regular hexagon of circumradius r has area 3 sqrt(3) / 2 r^2; 9 significant digits.
    assert signed_volume(mesh) == pytest.approx(3 * np.sqrt(3) / 2 * 2.0, rel=1e-8)
    assert mesh.is_watertight and report.flipped == ()
    assert report.notes == ("2 n-gons (over 4 corners) fan-triangulated",)


def test_crlf_trailing_spaces_and_rgb_vertices_read_as_plain(tmp_path):
    plain = read_obj(write(tmp_path, "plain.obj", ObjText().box((0, 0, 0), (1, 2, 3))))
    variants = [
        write(tmp_path, "crlf.obj", ObjText().box((0, 0, 0), (1, 2, 3)), newline="\r\n"),
        write(tmp_path, "spaces.obj", ObjText().box((0, 0, 0), (1, 2, 3)), trailing="  \t"),
        write(tmp_path, "rgb.obj", ObjText().box((0, 0, 0), (1, 2, 3), rgb=True)),
    ]
    for path in variants:
        soup = read_obj(path)
        np.testing.assert_array_equal(soup.vertices, plain.vertices)
        np.testing.assert_array_equal(soup.faces, plain.faces)
    np.testing.assert_array_equal(plain.vertices, box_corners((0, 0, 0), (1, 2, 3)))
    obj = meshio.load_mesh_parts(variants[2])
    assert signed_volume(obj.meshes[0]) == pytest.approx(6.0, rel=1e-12)


def test_corner_forms_and_missing_normals(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\n"
    text += "f 1/1 3/1 2/1\nf 1//7 2//7 4//7\nf 1/1/7 4/1/7 3/1/7\nf 2 3 \\\n 4\n"
    soup = read_obj(write(tmp_path, "forms.obj", text))
    np.testing.assert_array_equal(soup.faces, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert soup.notes == ("faces reference normal 7 but the file has 0 normals (normals ignored)",)
    obj = meshio.load_mesh_parts(write(tmp_path, "forms.obj", text))
    assert signed_volume(obj.meshes[0]) == pytest.approx(1 / 6, rel=1e-12)


def test_group_lines(tmp_path):
    text = ObjText().box((0, 0, 0), (1, 1, 1))  # before any group: named after the file
    text.line("g").box((2, 0, 0), (3, 1, 1))  # no name: OBJ's "default"
    text.line("o Big Table # comment").box((4, 0, 0), (5, 1, 1))
    text.line("g Stütze Bein").box((6, 0, 0), (7, 1, 1))
    text.line("o trailing_empty")
    soup = read_obj(write(tmp_path, "grp.obj", text))
    assert soup.group_names == ("grp", "default", "Big Table", "Stütze", "trailing_empty")
    assert soup.group_aliases == (
        (),
        ("default",),
        ("Big Table",),
        ("Stütze", "Bein"),
        ("trailing_empty",),
    )
    np.testing.assert_array_equal(np.bincount(soup.face_group), [12, 12, 12, 12])
    obj, report = meshio.load_mesh_parts(write(tmp_path, "grp.obj", text), return_report=True)
    assert obj.part_names == ("grp", "default", "Big Table", "Stütze")
    assert report.empty_groups == ("trailing_empty",)


def test_latin1_names_are_read(tmp_path):
    path = tmp_path / "latin.obj"
    path.write_bytes(b"g St\xfctze\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # not UTF-8
    assert read_obj(path).group_names[1] == "Stütze"


@pytest.mark.parametrize(
    "text, message",
    [
        ("v 0 0 0\nv 1 0 0\nf 1 2 9\n", r"bad.obj, line 3: vertex index 9 out of range \(1..2"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 -4\n", "line 4: vertex index -4 out of range"),
        ("v 0 0 0\nv 1 0 0\nf 1 2 0\n", "line 3: vertex index 0 out of range"),
        ("v 0 0\n", "line 1: a 'v' line needs 3 coordinates"),
        ("# x\nv 0 zero 0\n", "line 2: not a number"),
        ("v 0 0 0\nv 1 0 0\nf 1 2\n", "line 3: a face needs 3 corners"),
        ("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 x\n", "line 4: not a vertex index"),
        ("v 0 0 0\nv 1 0 0\n", "bad.obj: not a mesh: the file has no faces"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        meshio.load_mesh_parts(write(tmp_path, "bad.obj", text))


@pytest.mark.parametrize(
    "up_axis, expected", [("x", (3, 2, 1)), ("y", (1, 3, 2)), ("z", (1, 2, 3))]
)
def test_up_axis_turns_the_named_axis_to_plus_z(tmp_path, up_axis, expected):
    """A tetrahedron with its apex 1, 2, 3 along x, y, z: the file's up axis ends on +z by a
    rotation (volume kept), so the apex on that axis is the highest point."""
    text = "v 0 0 0\nv 1 0 0\nv 0 2 0\nv 0 0 3\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    obj = meshio.load_mesh_parts(write(tmp_path, "tet.obj", text), up_axis=up_axis)
    mesh = obj.meshes[0]
    top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    assert top[2] == pytest.approx({"x": 1, "y": 2, "z": 3}[up_axis])
    np.testing.assert_allclose(np.abs(mesh.extents), expected, atol=1e-12)
    assert signed_volume(mesh) == pytest.approx(1.0, rel=1e-12)  # 1 * 2 * 3 / 6, not mirrored
