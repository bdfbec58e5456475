"""Mesh primitives of the procedural generators: lofts, boxes, struts, slabs, swept tubes and
unions, plus the small polyline helpers the generators place parts with.

Every mesh builder returns a closed, outward-oriented ``trimesh.Trimesh`` (float64 vertices).
Coordinates are the generator's own units (z up), before ``objects.normalize``'s transform.
"""

from __future__ import annotations

import numpy as np
import trimesh

from repair_jax.objects import mesh_problems


def _finish(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def loft(rings: np.ndarray) -> trimesh.Trimesh:
    """Closed mesh through ``rings: [K, S, 3]`` (K >= 2 rings of S points, same winding), the
    first and last rings capped by fans around their centroids. Rings must be convex loops."""
    rings = np.asarray(rings, np.float64)
    k, s, _ = rings.shape
    idx = np.arange(k * s).reshape(k, s)
    faces = []
    for i in range(k - 1):
        a, b = idx[i], idx[i + 1]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        faces += [np.stack([a, a1, b1], 1), np.stack([a, b1, b], 1)]
    c0, c1 = k * s, k * s + 1
    faces.append(np.stack([np.full(s, c0), np.roll(idx[0], -1), idx[0]], 1))
    faces.append(np.stack([np.full(s, c1), idx[-1], np.roll(idx[-1], -1)], 1))
    vertices = np.concatenate(
        [rings.reshape(-1, 3), rings[0].mean(0)[None], rings[-1].mean(0)[None]]
    )
    return _finish(vertices, np.concatenate(faces))


def box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box from corner ``lo [3]`` to corner ``hi [3]``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def frame(d: np.ndarray, ref) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u, v) perpendicular to unit ``d``; u is ``ref`` made perpendicular to d."""
    ref = np.asarray(ref, float)
    u = ref - np.dot(ref, d) * d
    if np.linalg.norm(u) < 1e-6:
        ref = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
        u = ref - np.dot(ref, d) * d
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def section(sides: int, aspect: float = 1.0) -> np.ndarray:
    """Unit cross-section ``[S, 2]``: a square (sides == 4, half-width 1) or a regular polygon
    approximating a circle of radius 1; the second coordinate scaled by ``aspect``."""
    if sides == 4:
        pts = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    else:
        t = np.linspace(0, 2 * np.pi, sides, endpoint=False)
        pts = np.stack([np.cos(t), np.sin(t)], 1)
    return pts * np.array([1.0, aspect])


def strut(p0, p1, r0: float, r1: float, *, sides: int, ref=(1.0, 0, 0), aspect=1.0):
    """A straight bar from ``p0`` to ``p1``: square (sides == 4) or round cross-section of
    half-width ``r0`` at p0 tapering linearly to ``r1`` at p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    u, v = frame(d, ref)
    sec = section(sides, aspect)
    rings = [p + r * (sec[:, :1] * u + sec[:, 1:] * v) for p, r in ((p0, r0), (p1, r1))]
    return loft(np.stack(rings))


def outline(kind: str, hx: float, hy: float, rc: float = 0.0, n: int = 48) -> np.ndarray:
    """Convex outline ``[S, 2]`` counter-clockwise: ``"rrect"`` (rectangle of half-sizes hx, hy
    with corner radius rc; 4 points when rc == 0) or ``"ellipse"`` (semi-axes hx, hy)."""
    if kind == "ellipse":
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return np.stack([hx * np.cos(t), hy * np.sin(t)], 1)
    if rc <= 0:
        return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rc = min(rc, 0.95 * min(hx, hy))
    per = max(2, n // 4)
    pts = []
    for q, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        t = np.linspace(q * np.pi / 2, (q + 1) * np.pi / 2, per)
        cx, cy = sx * (hx - rc), sy * (hy - rc)
        pts.append(np.stack([cx + rc * np.cos(t), cy + rc * np.sin(t)], 1))
    return np.concatenate(pts)


def slab(outline_fn, z0: float, z1: float, bevel: float = 0.0) -> trimesh.Trimesh:
    """A horizontal slab from z0 to z1 with outline ``outline_fn(inset) -> [S, 2]``; a bevel
    insets the top edge by ``bevel`` over the top ``bevel`` of height."""

    def ring(inset, z):
        xy = outline_fn(inset)
        return np.concatenate([xy, np.full((len(xy), 1), z)], 1)

    if bevel > 1e-4:
        rings = [ring(0, z0), ring(0, z1 - bevel), ring(bevel, z1)]
    else:
        rings = [ring(0, z0), ring(0, z1)]
    return loft(np.stack(rings))


def sweep(path: np.ndarray, rn: float, rb: float, sides: int) -> trimesh.Trimesh:
    """A tube along a polyline ``path: [K, 3]`` lying in a vertical plane, capped at both ends.

    The cross-section is an ellipse (``sides`` points) or, for ``sides == 4``, a rectangle, of
    half-size ``rn`` in the path's plane and ``rb`` across it. Corners are mitred, so a polyline
    with sharp turns gives a bent bar and a dense arc gives a smooth tube.
    """
    path = np.asarray(path, float)
    seg = np.diff(path, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    d_in = np.concatenate([seg[:1], seg])
    d_out = np.concatenate([seg, seg[-1:]])
    tangent = d_in + d_out
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    miter = 1.0 / np.sum(tangent * d_in, axis=1)
    b = np.cross(seg[0], seg[len(seg) // 2])
    if np.linalg.norm(b) < 1e-9:
        b = np.cross(seg[0], [0, 0, 1.0])
    b /= np.linalg.norm(b)
    n = np.cross(b, tangent) * miter[:, None]
    sec = section(sides)
    rings = (
        path[:, None] + rn * sec[None, :, :1] * n[:, None] + rb * sec[None, :, 1:] * b[None, None]
    )
    return loft(rings)


def union(meshes) -> trimesh.Trimesh:
    """Boolean union (manifold engine) of closed meshes; one mesh is returned as is.

    Coplanar faces of different pieces can leave zero-height slivers; then the pieces are moved
    apart by a tiny, deterministic amount (1e-5 of their size per piece) and united again.
    """
    meshes = list(meshes)
    if len(meshes) == 1:
        return meshes[0]
    direction = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    size = max(m.scale for m in meshes)
    for attempt in range(4):
        pieces = [m.copy() for m in meshes]
        if attempt:
            for i, m in enumerate(pieces):
                m.apply_translation(direction * size * 1e-5 * attempt * (i + 1))
        out = trimesh.boolean.union(pieces, engine="manifold")
        if not mesh_problems(out):
            return out
    return out


def rotate_about(mesh: trimesh.Trimesh, angle: float, axis, point) -> trimesh.Trimesh:
    """``mesh`` rotated in place by ``angle`` (radians) about the line through ``point [3]``
    along ``axis [3]``; returned for chaining."""
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis, point))
    return mesh


def sample_segment(p0, p1, k: int = 24) -> np.ndarray:
    """``[k, 3]`` evenly spaced points from ``p0 [3]`` to ``p1 [3]`` (both included)."""
    t = np.linspace(0, 1, k)[:, None]
    return np.asarray(p0) * (1 - t) + np.asarray(p1) * t


def clearance(poly: np.ndarray, radius: float, obstacles) -> float:
    """Smallest gap between a tube (polyline, radius) and the obstacle tubes (negative: overlap)."""
    gap = np.inf
    for other, r in obstacles:
        d = np.linalg.norm(poly[:, None] - other[None], axis=-1).min()
        gap = min(gap, d - radius - r)
    return gap


def choice(rng, options, p=None):
    """One of ``options`` drawn with probabilities ``p`` (uniform when None): one
    ``rng.choice`` draw on the indices, so options of any type keep the RNG stream."""
    return options[int(rng.choice(len(options), p=p))]
