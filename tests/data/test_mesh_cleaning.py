"""Loading that cleans: each defect real OBJ files carry, reproduced in a fixture written here,
loaded with ``meshio.load_mesh_parts`` and checked against closed-form volumes, areas and counts."""

import numpy as np
import pytest

from repair_jax.data import cleaning, meshio
from tests.data.mesh_fixtures import ObjText, signed_volume, write

UNIT = ((0, 0, 0), (1, 1, 1))


def _load(path, **kwargs):
    return meshio.load_mesh_parts(path, return_report=True, **kwargs)


def _four_legs(text: ObjText, **box_kwargs) -> ObjText:
    for x, y in ((0, 0), (3, 0), (0, 3), (3, 3)):
        text.box((x, y, 0), (x + 1, y + 1, 2), **box_kwargs)
    return text


def test_split_vertex_box_with_vt_vn_loads_closed(tmp_path):
    path = write(tmp_path, "split.obj", ObjText().line("o Box").box(*UNIT, split=True))
    obj, report = _load(path)
    (mesh,) = obj.meshes
    assert obj.part_names == ("Box",)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12  # 24 corners welded to 8
    assert report.vertices_merged == 24 - 8
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert signed_volume(mesh) == pytest.approx(1.0, rel=1e-12)
    assert report.open_parts == () and report.nonmanifold_parts == ()
    raw = meshio.load_mesh_parts(path, clean=False)  # as read: six separate quads
    assert not raw.meshes[0].is_watertight and len(raw.meshes[0].vertices) == 24


@pytest.mark.parametrize("split", [False, True])
def test_inside_out_box_is_flipped(tmp_path, split):
    text = ObjText().line("g ok").box(*UNIT).line("g inverted")
    text.box((2, 0, 0), (4, 1, 1), invert=True, split=split)
    obj, report = _load(write(tmp_path, "inv.obj", text))
    volumes = dict(zip(obj.part_names, map(signed_volume, obj.meshes), strict=True))
    assert volumes == pytest.approx({"ok": 1.0, "inverted": 2.0}, rel=1e-12)
    assert report.flipped == (("inverted", 1),)
    assert all(m.is_volume for m in obj.meshes)


def test_inconsistent_winding_is_made_consistent(tmp_path):
    text = ObjText().line("o box").box(*UNIT)
    quad = text.lines[-1].split()[1:]  # turn one quad round: winding no longer consistent
    text.lines[-1] = "f " + " ".join(quad[::-1])
    obj, report = _load(write(tmp_path, "wound.obj", text))
    assert report.rewound == ("box",)
    assert obj.meshes[0].is_winding_consistent
    assert signed_volume(obj.meshes[0]) == pytest.approx(1.0, rel=1e-12)


def test_open_plane_and_open_tube_are_kept_and_reported(tmp_path):
    segments = 12
    text = ObjText().line("g slat").v([(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0)])
    text.line("f 1 2 3 4").line("g handle").tube(0.5, 0.0, 3.0, segments, center=(5, 5))
    obj, report = _load(write(tmp_path, "open.obj", text))
    assert obj.part_names == ("slat", "handle")
    assert report.open_parts == (("slat", 4), ("handle", 2 * segments))
    assert obj.meshes[0].area == pytest.approx(2.0, rel=1e-12)
    # The tube's area: 12 flat rectangles of chord 2 r sin(pi / n) and height 3.
    chord = 2 * 0.5 * np.sin(np.pi / segments)
    # The fixture writes coordinates to 9 significant digits: relative error below 1e-8.
    assert obj.meshes[1].area == pytest.approx(segments * chord * 3.0, rel=1e-8)
    assert report.flipped == ()  # an open surface has no inside to fix


def test_multi_name_group_keeps_first_name_and_splits_into_legs(tmp_path):
    text = _four_legs(
        ObjText().line("g seat").box((0, 0, 2), (4, 4, 2.5)).line("g leg4 leg leg2 leg3")
    )
    path = write(tmp_path, "maya.obj", text)
    obj, report = _load(path)
    assert obj.part_names == ("seat", "leg4")
    assert report.multi_name_groups == ("leg4 (also leg, leg2, leg3)",)
    assert signed_volume(obj.meshes[1]) == pytest.approx(4 * 2.0, rel=1e-12)
    split, report = _load(path, parts="group_components")
    assert split.part_names == ("seat", "leg4_0", "leg4_1", "leg4_2", "leg4_3")
    assert report.split_groups == (("leg4", 4),)
    lows = [tuple(m.bounds[0][:2]) for m in split.meshes[1:]]
    assert lows == [(0, 0), (3, 0), (0, 3), (3, 3)]  # file order
    assert [signed_volume(m) for m in split.meshes[1:]] == pytest.approx([2.0] * 4, rel=1e-12)


def test_empty_object_does_not_collapse_the_file(tmp_path):
    text = ObjText().line("o Camera").v([(9, 9, 9)])  # one vertex, no faces
    text.line("o top").box((0, 0, 1), (2, 2, 1.2)).line("o leg").box((0, 0, 0), (0.2, 0.2, 1))
    obj, report = _load(write(tmp_path, "empty_o.obj", text))
    assert obj.part_names == ("top", "leg")
    assert report.empty_groups == ("Camera",)
    assert obj.combined().bounds.max() == pytest.approx(2.0)  # the lone vertex is not loaded


def test_duplicate_group_names_are_separate_occurrences(tmp_path):
    text = ObjText()
    for k in range(5):
        text.line("g Cube").box((3 * k, 0, 0), (3 * k + 1 + k, 1, 1), split=True)
    obj, report = _load(write(tmp_path, "cubes.obj", text))
    assert obj.part_names == tuple(f"Cube_{k}" for k in range(5))
    volumes = [signed_volume(m) for m in obj.meshes]
    assert volumes == pytest.approx([1.0 + k for k in range(5)], rel=1e-12)
    assert all(m.is_watertight for m in obj.meshes)


def test_bottomless_cup_components(tmp_path):
    n = 16
    text = ObjText().line("o cup").tube(1.0, 0.0, 2.0, n).tube(0.9, 0.1, 2.0, n)
    for k in range(n):  # the rim joins the outer and inner top rings (vertices n+1.., 3n+1..)
        a, b = k + 1 + n, (k + 1) % n + 1 + n
        text.line(f"f {a} {b} {b + 2 * n} {a + 2 * n}")
    text.box((1.3, -0.1, 0.8), (1.5, 0.1, 1.2))  # a handle block standing clear of the wall
    path = write(tmp_path, "cup.obj", text)
    obj, report = _load(path, parts="components")
    assert obj.part_names == ("piece_0", "piece_1")  # the body (walls + rim), the handle
    assert report.open_parts == (("piece_0", 2 * n),)  # the two bottom rings: no bottom
    assert signed_volume(obj.meshes[1]) == pytest.approx(0.2 * 0.2 * 0.4, rel=1e-9)
    whole, report = _load(path)
    assert whole.part_names == ("cup",) and report.open_parts == (("cup", 2 * n),)


def test_leg_in_two_groups_is_one_component(tmp_path):
    """Sweet Home 3D writes a leg's caps and sides as two groups sharing corner positions."""
    caps = ObjText().line("g caps").box(*UNIT, skip=(0, 1, 2, 3))
    sides = caps.line("g sides").box(*UNIT, skip=(4, 5))
    path = write(tmp_path, "leg.obj", sides)
    groups, report = _load(path)
    assert groups.part_names == ("caps", "sides")
    assert report.open_parts == (("caps", 8), ("sides", 8))
    pieces, report = _load(path, parts="components")
    assert pieces.part_names == ("piece_0",) and report.open_parts == ()
    assert signed_volume(pieces.meshes[0]) == pytest.approx(1.0, rel=1e-12)
    both, report = _load(path, parts="group_components")
    assert both.part_names == ("caps_0", "caps_1", "sides") and report.split_groups == (
        ("caps", 2),
    )


def test_degenerate_and_duplicate_faces(tmp_path):
    text = ObjText().line("o box").box(*UNIT)
    quad = text.lines[-1]
    text.line(quad)  # the same quad twice
    text.line("f 1 1 2")  # a repeated vertex
    obj, report = _load(write(tmp_path, "dups.obj", text))
    assert report.duplicate_faces == 2 and report.degenerate_faces == 1
    assert len(obj.meshes[0].faces) == 12 and obj.meshes[0].is_volume


def test_sliver_closing_a_t_junction_is_kept(tmp_path):
    """A tetrahedron whose edge 1-2 is split at its midpoint m on one side only: the zero-area
    triangle (1, 2, m) closes the surface, so dropping it would open three edges."""
    text = ObjText()
    text.vertices([(0, 0, 0), (2, 0, 0), (0, 2, 0), (0, 0, 2), (1, 0, 0)])
    for face in ("1 3 2", "1 5 4", "5 2 4", "1 4 3", "2 3 4", "1 2 5"):
        text.line(f"f {face}")
    obj, report = _load(write(tmp_path, "tjunction.obj", text))
    mesh = obj.meshes[0]
    assert report.degenerate_faces == 0 and "1 zero-area faces kept" in report.notes[-1]
    assert mesh.is_watertight and signed_volume(mesh) == pytest.approx(8 / 6, rel=1e-12)


def test_internal_wall_between_glued_boxes_is_dropped(tmp_path):
    """Two closed unit boxes sharing the wall x = 1 (picoCAD builds solids so): the wall's two
    opposite copies go, leaving one watertight 2 x 1 x 1 box."""
    text = ObjText().line("o body").box(*UNIT)
    text.box((1, 0, 0), (2, 1, 1), skip=(0,))  # the right box without its -x quad, which is:
    first = text.vertices([(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)])
    # The right box's -x wall, wound opposite the left box's +x wall with the same diagonal.
    text.line(f"f {first + 2} {first + 1} {first} {first + 3}")
    obj, report = _load(write(tmp_path, "glued.obj", text))
    mesh = obj.meshes[0]
    assert report.internal_faces == 4 and report.nonmanifold_parts == ()
    assert mesh.is_watertight and signed_volume(mesh) == pytest.approx(2.0, rel=1e-12)


def test_double_sided_sheet_is_kept(tmp_path):
    text = ObjText().line("o card").v([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])
    text.line("f 1 2 3 4").line("f 3 2 1 4")  # the same quad, both sides, same diagonal 1-3
    obj, report = _load(write(tmp_path, "card.obj", text))
    assert report.internal_faces == 0 and len(obj.meshes[0].faces) == 4
    assert obj.meshes[0].area == pytest.approx(2.0, rel=1e-12)


def test_report_string_names_what_was_done(tmp_path):
    text = ObjText().line("o Empty").line("g seat").box(*UNIT, split=True).line("g slat")
    text.vertices([(0, 0, 2), (1, 0, 2), (1, 1, 2)])
    text.line("f -3 -2 -1").line("g leg").box((2, 0, -1), (3, 1, 0), invert=True)
    obj, report = _load(write(tmp_path, "summary.obj", text))
    assert report.part_names == obj.part_names == ("seat", "slat", "leg")
    lines = str(report).splitlines()
    assert lines[0].endswith("summary.obj: 3 parts (groups)")
    assert lines[1] == "  repaired: 16 vertices merged; inside-out: leg 1"
    assert lines[2:] == ["  empty groups dropped: Empty", "  open (boundary edges): slat 3"]
    assert report.repaired


def test_nonmanifold_part_is_reported(tmp_path):
    text = ObjText().line("o fan").v([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)])
    text.line("f 1 2 3").line("f 2 1 4").line("f 1 2 5")  # three faces on edge 1-2
    _, report = _load(write(tmp_path, "fan.obj", text))
    assert report.nonmanifold_parts == (("fan", 1),)
    assert cleaning.edge_defects(np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])) == (6, 1)


def test_only_degenerate_faces_is_an_error_naming_the_file(tmp_path):
    path = write(tmp_path, "flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n")
    with pytest.raises(ValueError, match="flat.obj: not a mesh: zero surface area"):
        meshio.load_mesh_parts(path)
    with pytest.raises(ValueError, match=r"flat.obj \(part 'flat'\).*zero surface area"):
        meshio.load_mesh_parts(path, clean=False)


def test_nan_vertex_error_names_file_and_part(tmp_path):
    path = write(
        tmp_path, "nan.obj", "g ok\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\ng bad\nv nan 0 0\nf 1 2 4\n"
    )
    with pytest.raises(ValueError, match=r"nan.obj \(part 'bad'\): 1 vertices are not finite"):
        meshio.load_mesh_parts(path)
