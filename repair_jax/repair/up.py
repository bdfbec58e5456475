"""Up-axis hypotheses for an object given with no known up axis (``Repairer(frame="so3")``).

An object stands on the floor: its up axis is, in the generators' objects and in most made ones,
the inward normal of a face of its convex hull that it can rest on (the feet of a chair, the
base of a table or a mug). :func:`hull_ups` lists those faces' normals, merged across the
triangles of one planar face, stable ones first (the centroid above the support polygon), each
group by area. A principal axis of the cloud (:func:`pca_ups`) is the other guess: the normal of
a slab, the axis of a body of revolution. :func:`tilts` turns a list of up axes into the
``[3, 3]`` rotations that :func:`repair_jax.repair.frame.bbox_frame` applies before its yaw.

Every hypothesis is equivariant: turning the input turns every up axis and tilt frame with it
(up to the sign of the tilt's x axis, which an even number of yaw hypotheses covers: a half
turn is one of them), so an object repairs the same however it is turned, to the precision of
the hull and the SVD (faces near the merge angle, or of equal area at the sixth place, can
merge or rank differently when turned).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from repair_jax.repair.choices import UP_HYPOTHESES

#: ``up`` choices of :func:`up_axes`: ``"pca"``: the six signed principal axes; ``"hull"``: the
#: six first hull faces (:func:`hull_ups`, padded with principal axes where there are fewer);
#: ``"hull+pca"``: both (twelve).
UPS = UP_HYPOTHESES

#: Hull triangles within this angle (degrees) and this fraction of the cloud's diagonal in
#: offset are one face.
MERGE_DEG = 10.0
MERGE_OFFSET = 0.02


def _checked(points) -> np.ndarray:
    """``points`` as ``[M, 3]`` float64, ``M >= 4`` and finite, else a ``ValueError``."""
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4 or not np.all(np.isfinite(p)):
        raise ValueError(
            f"up hypotheses need [M >= 4, 3] finite points, got shape {p.shape}"
            + ("" if np.all(np.isfinite(p)) else " with NaN or inf")
        )
    return p


def pca_ups(points) -> list[np.ndarray]:
    """The six signed principal axes ``[3]`` of ``points: [M, 3]`` (largest variance first)."""
    p = _checked(points)
    _, _, vt = np.linalg.svd(p - p.mean(0), full_matrices=False)
    return [sign * axis for axis in vt for sign in (1.0, -1.0)]


def hull_ups(points, weights=None) -> list[np.ndarray]:
    """Up axes ``[3]`` of the faces of the convex hull of ``points: [M, 3]`` the cloud could
    rest on: the inward unit normal of each planar face (hull triangles merged within
    :data:`MERGE_DEG` and :data:`MERGE_OFFSET`), stable faces first (the centroid, with
    ``weights [M]`` if given, projects inside the face's polygon), each part by face area,
    largest first. Empty for a flat or degenerate cloud (Qhull cannot build a 3-D hull)."""
    p = _checked(points)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (len(p),) or not np.all(w >= 0) or not w.sum() > 0:
        raise ValueError(f"hull_ups: weights must be [{len(p)}] >= 0, not all 0, got {w.shape}")
    p = p - (w[:, None] * p).sum(0) / w.sum()  # from the centroid: the merge is where-free
    try:
        hull = ConvexHull(p)
    except (QhullError, ValueError):
        return []
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    tri = p[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    diagonal = np.linalg.norm(p.max(0) - p.min(0))
    free = np.ones(len(area), bool)
    faces = []  # (not stable, -area, up)
    for f in np.argsort(-area, kind="stable"):
        if not free[f]:
            continue
        group = (
            free
            & (normals @ normals[f] > np.cos(np.radians(MERGE_DEG)))
            & (np.abs(offsets - offsets[f]) < MERGE_OFFSET * diagonal)
        )
        free &= ~group
        n = (area[group, None] * normals[group]).sum(0)
        if np.linalg.norm(n) < 1e-12:  # slivers of no area: no face to rest on
            continue
        n /= np.linalg.norm(n)
        corners = p[np.unique(hull.simplices[group])]
        faces.append((not _over(corners, n), -area[group].sum(), -n))
    faces.sort(key=lambda f: f[:2])
    return [f[2] for f in faces]


def _over(corners, normal) -> bool:
    """Whether the origin (the centroid, in :func:`hull_ups`) projects along ``normal`` into the
    convex polygon of ``corners``."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    basis = np.stack([u, v], 1)
    try:
        polygon = ConvexHull(corners @ basis)
    except (QhullError, ValueError):  # a sliver: nothing rests on it
        return False
    # unit edge normals: a distance, with room for rounding on an edge (in the cloud's units)
    slack = 1e-9 * (1.0 + np.abs(corners).max())
    return bool(np.all(polygon.equations[:, 2] <= slack))  # the origin's distances


def part_weights(points, point_mask, part_mask) -> np.ndarray:
    """``[M]`` weights of the real points of one padded object (``points [P, N, 3]``, in the
    order of :func:`repair_jax.repair.frame.observed_points`) that make their mean the centroid
    of the surface, not of the samples: every part is sampled to the same budget, so a handle
    has as many points as a mug's body. Each point weighs its part's hull area over its part's
    point count (a flat part: its joggled hull, about twice its area; a part of fewer than
    four points, or a line: weight 1e-12, nothing to weigh)."""
    pts, pm, km = np.asarray(points, np.float64), np.asarray(point_mask), np.asarray(part_mask)
    out = []
    for j in np.flatnonzero(km):
        q = pts[j][pm[j]]
        if len(q) == 0:
            continue
        try:
            area = ConvexHull(q).area
        except (QhullError, ValueError):
            try:
                area = ConvexHull(q, qhull_options="QJ").area
            except (QhullError, ValueError):  # a point or a line: no surface
                area = 0.0
        out.append(np.full(len(q), max(area, 1e-12) / len(q)))
    return np.concatenate(out) if out else np.zeros(0)


def up_axes(points, up: str = "pca", weights=None) -> list[np.ndarray]:
    """Up hypotheses ``[3]`` of ``points: [M, 3]`` for ``up`` (one of :data:`UPS`; ``weights``
    as for :func:`hull_ups`): always six (``"pca"``, ``"hull"``) or twelve (``"hull+pca"``), so
    the number of hypotheses, and the compiled shapes, never depend on the cloud."""
    if up not in UPS:
        raise ValueError(f"up must be one of {', '.join(map(repr, UPS))}, got {up!r}")
    pca = pca_ups(points)
    if up == "pca":
        return pca
    hull = hull_ups(points, weights)[:6]
    hull += pca[: 6 - len(hull)]  # a degenerate hull: the principal axes fill in
    return hull if up == "hull" else hull + pca


def tilts(points, ups) -> list[np.ndarray]:
    """One tilt ``[3, 3]`` (rows: the new x, y, z) per up axis in ``ups``: it turns that axis to
    +z; the new x is the cloud's first principal axis (its second where the first is within
    60 degrees of up) made orthogonal to up."""
    p = _checked(points)
    _, _, vt = np.linalg.svd(p - p.mean(0), full_matrices=False)
    out = []
    for up in ups:
        a = vt[0] if abs(up @ vt[0]) < 0.5 else vt[1]
        x = a - (a @ up) * up
        x /= np.linalg.norm(x)
        out.append(np.stack([x, np.cross(up, x), up]))
    return out
