"""Segmentation without a volume (issue 13): open, inside-out, non-manifold, interpenetrating and
multi-component meshes segment with every backend; one-mesh mugs get their handles.

Every fixture is built here in memory; the expected pieces are known from the construction."""

import numpy as np
import pytest
import trimesh

from repair_jax import segment
from repair_jax.data.sampling import sample_surface_points
from repair_jax.objects import PartedObject

BACKENDS = ("crease", "coacd", "auto")


def _box(extents, centre):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(centre)
    return box


def _drop_faces(mesh, bad):
    """``mesh`` without the faces where ``bad(face centre) -> bool`` (an open surface)."""
    keep = ~bad(mesh.triangles_center)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


def _split_vertices(mesh):
    """Every face with its own three vertices (as OBJ files with per-face normals/UVs load)."""
    tri = mesh.triangles.reshape(-1, 3)
    return trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)


def _open_tube():
    tube = trimesh.creation.cylinder(radius=0.1, height=0.8, sections=16)
    tube = _drop_faces(tube, lambda c: np.abs(c[:, 2]) > 0.39)  # both end caps gone
    tube.apply_translation([0.5, 0, 0.4])
    return tube


def _plane():
    return trimesh.Trimesh(
        [[-0.3, -0.3, 0.0], [0.3, -0.3, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0]], [[0, 1, 2], [0, 2, 3]]
    )


def _capless_box(centre):
    """A box without its top and bottom (the legs of a chair modelled as four quads)."""
    return _drop_faces(_box([0.1, 0.1, 0.5], centre), lambda c: np.abs(c[:, 2] - centre[2]) > 0.2)


def _inside_out(mesh):
    return trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)


def _cases():
    """name -> (parts as given, [P] part of the construction each given part holds, or the
    construction pieces of a single mesh as a list of meshes)."""
    seat = _box([0.6, 0.6, 0.05], [0, 0, 0.5])
    legs = [_capless_box([x, y, 0.25]) for x in (-0.2, 0.2) for y in (-0.2, 0.2)]
    wedge_a = _box([0.2, 0.4, 0.3], [-0.1, 0, 0.15])
    wedge_b = _box([0.2, 0.4, 0.3], [0.1, 0, 0.15])  # shares the face x = 0 with wedge_a
    through = _box([0.1, 0.1, 0.9], [0, 0, 0.35])  # runs through the seat: interpenetrating
    return {
        "tube_and_plane": [_open_tube(), _plane()],
        "open_legs_seat": [seat, *legs],
        "inside_out_boxes": [
            _inside_out(_box([0.3] * 3, [0, 0, 0.15])),
            _box([0.3] * 3, [1, 0, 0.15]),
        ],
        "non_manifold_wedges": [wedge_a, wedge_b, _box([0.2] * 3, [0.6, 0, 0.1])],
        "interpenetrating_open": [_drop_faces(seat, lambda c: c[:, 2] > 0.52), through],
        "split_vertex_soup": [_split_vertices(trimesh.util.concatenate([seat, *legs]))],
    }


def _expected_pieces(name, parts, as_parts):
    """The construction pieces. The soup: its boxes. The wedges are one body either way: given
    as closed parts, their union fuses them into one box; given as one mesh, they share the
    wall's (non-manifold) edges, glued blocks of one solid (``segment.merge_glued``)."""
    if name == "non_manifold_wedges":
        return [trimesh.util.concatenate(parts[:2]), parts[2]]
    if name == "split_vertex_soup":
        seat = _box([0.6, 0.6, 0.05], [0, 0, 0.5])
        legs = [_capless_box([x, y, 0.25]) for x in (-0.2, 0.2) for y in (-0.2, 0.2)]
        return [seat, *legs]
    return parts


def _sample(pieces, n=1500, seed=0):
    obj = PartedObject("thing", tuple(f"p{i}" for i in range(len(pieces))), tuple(pieces), "gt")
    return sample_surface_points(obj, n, seed)


@pytest.mark.parametrize("method", BACKENDS)
@pytest.mark.parametrize("name", list(_cases()))
def test_every_defect_segments_into_its_pieces(name, method):
    parts = _cases()[name]
    pts, _ = _sample(parts)
    one = trimesh.util.concatenate(parts)
    if name == "non_manifold_wedges":
        one.merge_vertices()  # the wedges share the wall's vertices: 4 faces on its edges
    for given in (parts, [one]):  # as parts, and as one mesh
        _, gt = _sample(_expected_pieces(name, parts, as_parts=len(given) > 1))
        obj = PartedObject(
            "table", tuple(f"part{i}" for i in range(len(given))), tuple(given), name
        )
        ids = segment.segment(obj, pts, method=method)
        assert ids.dtype == np.int32 and ids.shape == (len(pts),)
        np.testing.assert_array_equal(np.unique(ids), np.arange(ids.max() + 1))
        # Every construction piece is a box, a tube or a plane: one segment each. Points lie
        # exactly on their piece's faces, so the partition is exact, except on the wedges'
        # shared wall (x = 0), which lies on both wedges: left out.
        clear = ~np.isclose(pts[:, 0], 0.0) if name == "non_manifold_wedges" else slice(None)
        assert segment.adjusted_rand_index(gt[clear], ids[clear]) == 1.0, (name, method)


def test_union_path_kept_for_volumes():
    parts = [_box([0.6, 0.6, 0.05], [0, 0, 0.5]), _box([0.1, 0.1, 0.5], [0, 0, 0.25])]
    surface = segment.segmentation_surface(PartedObject("table", ("a", "b"), tuple(parts), "t"))
    assert surface.union and surface.repairs == ()
    opened = [parts[0], _capless_box([0, 0, 0.25])]
    surface = segment.segmentation_surface(PartedObject("table", ("a", "b"), tuple(opened), "t"))
    assert not surface.union and any("part 1 ('b')" in r for r in surface.repairs)


def test_clean_pieces_orients_outward():
    box = _inside_out(_box([0.2, 0.3, 0.4], [0, 0, 0]))
    (piece,) = segment.clean_pieces(_split_vertices(box))
    assert piece.is_volume and piece.volume == pytest.approx(0.2 * 0.3 * 0.4)
    tube = _inside_out(_open_tube())
    (piece,) = segment.clean_pieces(tube)
    # Outward: every side face's normal points away from the tube's axis (x = 0.5, y = 0).
    radial = piece.triangles_center[:, :2] - [0.5, 0.0]
    assert np.all(np.sum(piece.face_normals[:, :2] * radial, axis=1) > 0)


def test_errors_name_object_and_part():
    box = _box([0.2] * 3, [0, 0, 0])
    bad = trimesh.Trimesh(box.vertices * np.nan, box.faces, process=False)
    obj = PartedObject("chair", ("seat", "leg"), (box, bad), "my-chair")
    pts = box.sample(100, seed=0) if False else trimesh.sample.sample_surface(box, 100, seed=0)[0]
    for method in BACKENDS:
        with pytest.raises(ValueError, match=r"my-chair: part 1 \('leg'\) has non-finite"):
            segment.segment(obj, pts, method=method)
    empty = PartedObject("chair", ("seat",), (trimesh.Trimesh(),), "void")
    with pytest.raises(ValueError, match="void: no part has a face"):
        segment.segment(empty, pts, method="crease")


# ------------------------------------------------------------------------------------------
# One-mesh mugs: a body of revolution with handles


def _one_mesh_mug(handles, smooth_iterations):
    """A revolved cup (outer radius 0.35, wall 0.08, floor 0.08) fused by a union with torus
    handles at +x (and -x), subdivided and Taubin-smoothed so the joints are fillets without
    a crease. Returns the mesh; a handle's points are those with ``|x| > 0.35``."""
    profile = [[0, 0], [0.35, 0], [0.35, 1.0], [0.27, 1.0], [0.27, 0.08], [0, 0.08]]
    parts = [trimesh.creation.revolve(np.array(profile), sections=32)]
    for sign in (1, -1)[:handles]:
        ring = trimesh.creation.torus(0.22, 0.04, major_sections=32, minor_sections=8)
        ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        ring.apply_translation([sign * 0.55, 0, 0.5])  # inner side at |x| = 0.29, in the wall
        parts.append(ring)
    mesh = trimesh.boolean.union(parts, engine="manifold").subdivide_to_size(0.08)
    if smooth_iterations:
        trimesh.smoothing.filter_taubin(mesh, iterations=smooth_iterations)
    return mesh


@pytest.mark.parametrize("handles", [1, 2])
def test_one_mesh_mug_handles(handles):
    mesh = _one_mesh_mug(handles, smooth_iterations=30)
    obj = PartedObject("mug", ("mug",), (mesh,), f"mug-{handles}")
    pts, _ = sample_surface_points(obj, 2048, 0)
    # Without the revolution rule the smoothed joints leave no crease: the handles are lost.
    plain = segment.segment(obj, pts, method="crease", config=segment.CreaseConfig())
    assert plain.max() + 1 < handles + 1
    truth = np.where(np.abs(pts[:, 0]) > 0.35, np.sign(pts[:, 0]), 0)
    # The fillets (smoothing over ~4 edges of 0.08) and the profile tolerance (12% of 0.35 =
    # 0.042) blur the body/handle boundary within |x| in (0.30, 0.43): left out of the check.
    clear = (np.abs(pts[:, 0]) < 0.30) | (np.abs(pts[:, 0]) > 0.43)
    for method in ("crease", "auto"):
        ids = segment.segment(obj, pts, method=method)
        assert ids.max() + 1 == handles + 1
        assert segment.adjusted_rand_index(truth[clear], ids[clear]) == 1.0


def test_revolution_rule_ignores_furniture_and_plain_revolved_bodies():
    table = trimesh.util.concatenate(
        [_box([1, 0.6, 0.05], [0, 0, 0.7])]
        + [_box([0.05, 0.05, 0.7], [x, y, 0.35]) for x in (-0.45, 0.45) for y in (-0.25, 0.25)]
    )
    faces = np.ones(len(table.faces), bool)
    assert segment.revolved_protrusions(table, faces) is None
    cup = _one_mesh_mug(0, smooth_iterations=0)
    handles = segment.revolved_protrusions(cup, np.ones(len(cup.faces), bool))
    assert handles is not None and np.all(handles == -1)
