"""Every loading defect class, end to end: an OBJ fixture written here, loaded and cleaned by
``meshio.load_mesh_parts``, then segmented by every backend, as one mesh (a user's file without
parts) and as the loader's parts. No error, contiguous ids, and the construction's pieces found
(each piece is a box, a plane, a tube or a cup wall: one segment each, no concave crease inside)."""

import numpy as np
import pytest

from repair_jax import segment
from repair_jax.data import meshio
from repair_jax.data.sampling import sample_surface_points
from repair_jax.objects import PartedObject
from tests.data.mesh_fixtures import ObjText, write

BACKENDS = ("crease", "coacd", "auto")


def _legs(text: ObjText, **box_kwargs) -> ObjText:
    for x, y in ((0, 0), (3, 0), (0, 3), (3, 3)):
        text.box((x, y, 0), (x + 1, y + 1, 2), **box_kwargs)
    return text


def _bottomless_cup(n: int = 16) -> ObjText:
    text = ObjText().line("o cup").tube(1.0, 0.0, 2.0, n).tube(0.9, 0.1, 2.0, n)
    for k in range(n):  # the rim joins the outer and inner top rings
        a, b = k + 1 + n, (k + 1) % n + 1 + n
        text.line(f"f {a} {b} {b + 2 * n} {a + 2 * n}")
    return text.box((1.3, -0.1, 0.8), (1.5, 0.1, 1.2))  # a handle block clear of the wall


def _fixtures() -> dict[str, tuple[ObjText, int]]:
    """name -> (OBJ text, number of connected pieces = segments expected)."""
    seat = ((0, 0, 2.2), (4, 4, 2.6))  # clear of the legs: pieces are separate
    return {
        "split_vertex_vt_vn": (
            _legs(ObjText().line("g seat").box(*seat, split=True), split=True),
            5,
        ),
        "inside_out": (_legs(ObjText().line("g seat").box(*seat, invert=True), invert=True), 5),
        "multi_name_group": (_legs(ObjText().line("g seat").box(*seat).line("g leg4 leg leg2")), 5),
        "empty_o": (
            ObjText()
            .line("o Camera")
            .v([(9, 9, 9)])
            .line("o top")
            .box(*seat)
            .line("o leg")
            .box((0, 0, 0), (1, 1, 2)),
            2,
        ),
        "open_plane_and_tube": (
            ObjText()
            .line("g slat")
            .v([(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0)])
            .line("f 1 2 3 4")
            .line("g handle")
            .tube(0.5, 0.0, 3.0, 12, center=(5, 5)),
            2,
        ),
        "capless_legs": (_legs(ObjText().line("g seat").box(*seat), skip=(4, 5)), 5),
        "bottomless_cup": (_bottomless_cup(), 2),
    }


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("objs")
    out = {}
    for name, (text, pieces) in _fixtures().items():
        path = write(folder, f"{name}.obj", text)
        obj = meshio.load_mesh_parts(path, label="table", parts="components", normalize=True)
        assert obj.num_parts == pieces, name  # the fixture is what it claims
        out[name] = obj
    return out


@pytest.mark.parametrize("method", BACKENDS)
@pytest.mark.parametrize("name", list(_fixtures()))
def test_loaded_file_segments_into_its_pieces(loaded, name, method):
    obj = loaded[name]
    points, gt = sample_surface_points(obj, 1200, seed=0)
    whole = PartedObject(obj.label, ("object",), (obj.combined(),), obj.name)
    for given in (whole, obj):
        ids = segment.segment(given, points, method=method)
        assert ids.dtype == np.int32 and ids.shape == (len(points),)
        np.testing.assert_array_equal(np.unique(ids), np.arange(ids.max() + 1))
        assert segment.adjusted_rand_index(gt, ids) == 1.0, (name, method, given.num_parts)


@pytest.mark.parametrize(
    "method",
    # CoACD takes about 8 s here: slow
    [pytest.param(m, marks=pytest.mark.slow) if m == "coacd" else m for m in BACKENDS],
)
def test_up_axis_gives_the_z_up_segmentation(method):
    """A y-up mug (handle fused, one mesh: the body-of-revolution rule needs the up axis) gives,
    with ``up_axis="y"``, exactly the ids of the same mug z-up. Exact: the quarter turn's matrix
    holds only 0 and +-1, so turning there and back reproduces every coordinate bit for bit."""
    from repair_jax.data import shapes
    from repair_jax.objects import rotated, up_axis_matrix

    mug = shapes.generate("mug", 3)
    points, _ = sample_surface_points(mug, 1000, seed=0)
    whole = PartedObject("mug", ("object",), (mug.combined(),), "mug")
    r = up_axis_matrix("y")
    ref = segment.segment(whole, points, method=method)
    got = segment.segment(rotated(whole, r.T), points @ r, method=method, up_axis="y")
    assert ref.max() >= 1  # the handle is found: the check is not on a single segment
    np.testing.assert_array_equal(got, ref)
