"""Procedural chairs, tables and mugs as named parts, seeded and deterministic.

Conventions (every generated object):

* z is up. The object stands on the floor ``z = 0``, its bounding box is centred on x/y, and it
  is scaled so that the largest bounding-box extent of the *base* object (the object without the
  out-of-distribution extra parts) is 1. Extra parts use the same transform, so ``generate(label,
  seed, extra_parts=k)`` is ``generate(label, seed)`` with ``k`` more parts appended.
* A chair faces +y (its back is at -y); a mug's first handle points along +x.
* Every part is a closed, consistently oriented (watertight) mesh without degenerate faces, and it
  overlaps a neighbour a little (legs go into the seat, slats into rails, handles into the mug
  wall), so the boolean union of the parts is one connected watertight solid.

Part names: chairs ``seat, leg_*, back, arm_*, stretcher_*``; tables ``top, leg_*, apron_*,
shelf`` or ``top, pedestal, base``; mugs ``body, handle_*``.

Out-of-distribution variants (seed thesis section 5.5.1): ``extra_parts`` redundant legs under
the seat/top (vertical, at positions clear of every other leg, stretcher and apron) or extra
handles around the mug body at other angles and heights (clear of the other handles).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from repair_jax.objects import (
    PartedObject,
    _normalisation,
    mesh_problems,
    solid_bodies,
    validate_mesh,
)

CLASSES = ("chair", "table", "mug")

# ----------------------------------------------------------------------------------------------
# Primitives. Each returns a closed, outward-oriented trimesh.


def _finish(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _loft(rings: np.ndarray) -> trimesh.Trimesh:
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


def _box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box from corner ``lo [3]`` to corner ``hi [3]``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def _frame(d: np.ndarray, ref) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u, v) perpendicular to unit ``d``; u is ``ref`` made perpendicular to d."""
    ref = np.asarray(ref, float)
    u = ref - np.dot(ref, d) * d
    if np.linalg.norm(u) < 1e-6:
        ref = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
        u = ref - np.dot(ref, d) * d
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _section(sides: int, aspect: float = 1.0) -> np.ndarray:
    """Unit cross-section ``[S, 2]``: a square (sides == 4, half-width 1) or a regular polygon
    approximating a circle of radius 1; the second coordinate scaled by ``aspect``."""
    if sides == 4:
        pts = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    else:
        t = np.linspace(0, 2 * np.pi, sides, endpoint=False)
        pts = np.stack([np.cos(t), np.sin(t)], 1)
    return pts * np.array([1.0, aspect])


def _strut(p0, p1, r0: float, r1: float, *, sides: int, ref=(1.0, 0, 0), aspect=1.0):
    """A straight bar from ``p0`` to ``p1``: square (sides == 4) or round cross-section of
    half-width ``r0`` at p0 tapering linearly to ``r1`` at p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    u, v = _frame(d, ref)
    sec = _section(sides, aspect)
    rings = [p + r * (sec[:, :1] * u + sec[:, 1:] * v) for p, r in ((p0, r0), (p1, r1))]
    return _loft(np.stack(rings))


def _outline(kind: str, hx: float, hy: float, rc: float = 0.0, n: int = 48) -> np.ndarray:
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


def _slab(outline_fn, z0: float, z1: float, bevel: float = 0.0) -> trimesh.Trimesh:
    """A horizontal slab from z0 to z1 with outline ``outline_fn(inset) -> [S, 2]``; a bevel
    insets the top edge by ``bevel`` over the top ``bevel`` of height."""

    def ring(inset, z):
        xy = outline_fn(inset)
        return np.concatenate([xy, np.full((len(xy), 1), z)], 1)

    if bevel > 1e-4:
        rings = [ring(0, z0), ring(0, z1 - bevel), ring(bevel, z1)]
    else:
        rings = [ring(0, z0), ring(0, z1)]
    return _loft(np.stack(rings))


def _sweep(path: np.ndarray, rn: float, rb: float, sides: int) -> trimesh.Trimesh:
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
    sec = _section(sides)
    rings = (
        path[:, None] + rn * sec[None, :, :1] * n[:, None] + rb * sec[None, :, 1:] * b[None, None]
    )
    return _loft(rings)


def _union(meshes) -> trimesh.Trimesh:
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


def _rotate_about(mesh: trimesh.Trimesh, angle: float, axis, point) -> trimesh.Trimesh:
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis, point))
    return mesh


# ----------------------------------------------------------------------------------------------
# Footprints (the region under a seat or table top where legs may stand).


@dataclasses.dataclass(frozen=True)
class _Footprint:
    kind: str  # "rrect" | "ellipse"
    hx: float
    hy: float
    rc: float = 0.0

    def outline(self, inset: float = 0.0, n: int = 48) -> np.ndarray:
        if self.kind == "ellipse":
            return _outline("ellipse", self.hx - inset, self.hy - inset, n=n)
        rc = max(self.rc - inset, 0.3 * self.rc) if self.rc > 0 else 0.0
        return _outline("rrect", self.hx - inset, self.hy - inset, rc, n=n)

    def contains(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """``xy: [..., 2]`` -> ``[...]`` bool: at least ``margin`` inside the outline."""
        xy = np.asarray(xy, float)
        if self.kind == "ellipse":
            r = np.sqrt((xy[..., 0] / self.hx) ** 2 + (xy[..., 1] / self.hy) ** 2)
            return (1 - r) * min(self.hx, self.hy) >= margin
        q = np.abs(xy) - (np.array([self.hx, self.hy]) - self.rc)
        dist = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0) - self.rc
        return dist <= -margin


def _leg_layout(rng, fp: _Footprint, n: int, inset: float, margin: float) -> np.ndarray:
    """``[n, 2]`` leg positions sorted by angle, each at least ``margin`` inside ``fp``."""
    ax, ay = fp.hx - inset, fp.hy - inset
    if fp.kind == "rrect":
        corners = [(ax, ay), (-ax, ay), (-ax, -ay), (ax, -ay)]
        flip = 1 if rng.random() < 0.5 else -1
        if n == 3:
            pts = [(0, flip * ay), (ax, -flip * ay), (-ax, -flip * ay)]
        elif n == 4:
            pts = corners
        elif n == 5:
            pts = corners + [(0, flip * ay)]
        else:
            pts = corners + [(ax, 0), (-ax, 0)]
        pts = np.array(pts, float)
    else:
        theta0 = np.pi / 2 + (np.pi / n if rng.random() < 0.5 else 0.0)
        t = theta0 + 2 * np.pi * np.arange(n) / n
        pts = np.stack([ax * np.cos(t), ay * np.sin(t)], 1)
    for i in range(n):
        for s in np.linspace(1.0, 0.2, 81):
            if fp.contains(pts[i] * s, margin):
                pts[i] = pts[i] * s
                break
    order = np.argsort(np.arctan2(pts[:, 1], pts[:, 0]))
    return pts[order]


@dataclasses.dataclass
class _Support:
    """What the OOD step needs to paste extra legs under a seat or top."""

    footprint: _Footprint
    z_attach: float  # leg tops end here (inside the seat/top)
    leg_half: float  # half-width of a leg at its top
    leg_taper: float
    sides: int
    obstacles: list  # (polyline [K, 3], radius) of legs, stretchers, aprons, columns
    keep_out_radius: float = 0.0  # around the origin (a pedestal base), preferred to avoid


def _sample_segment(p0, p1, k: int = 24) -> np.ndarray:
    t = np.linspace(0, 1, k)[:, None]
    return np.asarray(p0) * (1 - t) + np.asarray(p1) * t


def _clearance(poly: np.ndarray, radius: float, obstacles) -> float:
    """Smallest gap between a tube (polyline, radius) and the obstacle tubes (negative: overlap)."""
    gap = np.inf
    for other, r in obstacles:
        d = np.linalg.norm(poly[:, None] - other[None], axis=-1).min()
        gap = min(gap, d - radius - r)
    return gap


def _extra_legs(rng, support: _Support, count: int, z_floor: float, start: int):
    """``count`` vertical legs at free positions under the support; names from ``leg_<start>``."""
    parts = []
    fp = support.footprint
    half = support.leg_half
    obstacles = list(support.obstacles)
    for j in range(count):
        placed = None
        for attempt in range(600):
            if attempt and attempt % 100 == 0:
                half *= 0.8  # crowded: thinner redundant legs
            radius = half * (np.sqrt(2) if support.sides == 4 else 1.0)
            margin = radius + 0.004
            xy = rng.uniform(-1, 1, 2) * np.array([fp.hx, fp.hy])
            if not fp.contains(xy, margin):
                continue
            if attempt < 300 and np.linalg.norm(xy) < support.keep_out_radius + radius:
                continue
            top = np.array([xy[0], xy[1], support.z_attach])
            bottom = np.array([xy[0], xy[1], z_floor])
            poly = _sample_segment(bottom, top)
            if _clearance(poly, radius, obstacles) < 0.004:
                continue
            placed = (bottom, top, radius)
            break
        if placed is None:
            raise RuntimeError("could not place a redundant leg (should not happen)")
        bottom, top, radius = placed
        mesh = _strut(
            bottom, top, half * support.leg_taper, half, sides=support.sides, ref=(1.0, 0, 0)
        )
        parts.append((f"leg_{start + j}", mesh))
        obstacles.append((_sample_segment(bottom, top), radius))
    return parts


def _legs(positions: np.ndarray, z_top: float, *, half, taper, splay, sides, fp_kind):
    """Legs from the floor (z = 0) up to ``z_top`` at ``positions [n, 2]`` (their tops), splayed
    outward by angle ``splay``. Returns (meshes, (bottom [n, 3], top [n, 3]))."""
    tops = np.concatenate([positions, np.full((len(positions), 1), z_top)], 1)
    out = positions / np.maximum(np.linalg.norm(positions, axis=1, keepdims=True), 1e-9)
    bottoms = tops.copy()
    bottoms[:, 2] = 0.0
    bottoms[:, :2] += out * z_top * np.tan(splay)
    meshes = []
    for b, t, o in zip(bottoms, tops, out, strict=True):
        ref = (o[0], o[1], 0.0) if fp_kind == "ellipse" or splay > 0 else (1.0, 0, 0)
        meshes.append(_strut(b, t, half * taper, half, sides=sides, ref=ref))
    return meshes, (bottoms, tops)


def _on_legs(bottoms, tops, z):
    """Leg axis points ``[n, 3]`` at height z (legs run from bottoms to tops)."""
    f = (z - bottoms[:, 2]) / (tops[:, 2] - bottoms[:, 2])
    return bottoms + (tops - bottoms) * f[:, None]


def _choice(rng, options, p=None):
    return options[int(rng.choice(len(options), p=p))]


# ----------------------------------------------------------------------------------------------
# Chairs.


def _chair(rng):
    seat_kind = _choice(rng, ("box", "rounded", "round"), p=(0.45, 0.3, 0.25))
    if seat_kind == "round":
        r = rng.uniform(0.18, 0.32)
        fp = _Footprint("ellipse", r * rng.uniform(0.9, 1.1), r * rng.uniform(0.9, 1.1))
    else:
        hx, hy = rng.uniform(0.17, 0.34), rng.uniform(0.16, 0.33)
        rc = rng.uniform(0.1, 0.45) * min(hx, hy) if seat_kind == "rounded" else 0.0
        fp = _Footprint("rrect", hx, hy, rc)
    ts = rng.uniform(0.02, 0.1)
    seat_top = rng.uniform(0.3, 0.8)
    seat_bottom = seat_top - ts
    bevel = rng.uniform(0, 0.4) * ts if rng.random() < 0.4 else 0.0
    seat = _slab(fp.outline, seat_bottom, seat_top, bevel)
    parts = [("seat", seat)]

    # Legs.
    n_legs = int(_choice(rng, (3, 4, 5, 6), p=(0.12, 0.6, 0.14, 0.14)))
    sides = int(_choice(rng, (4, 6, 8, 12, 16, 24), p=(0.4, 0.05, 0.1, 0.15, 0.15, 0.15)))
    half = rng.uniform(0.011, 0.04)
    taper = rng.uniform(0.45, 1.0) if rng.random() < 0.4 else 1.0
    radius = half * (np.sqrt(2) if sides == 4 else 1.0)
    z_leg_top = seat_bottom + ts / 2
    splay = 0.0
    if rng.random() < 0.45:
        max_splay = np.arcsin(min(1.0, 0.35 * ts / radius))
        splay = min(rng.uniform(np.radians(3), np.radians(14)), max_splay)
    inset = rng.uniform(0.0, 0.25) * min(fp.hx, fp.hy)
    margin = radius + 0.004 + ts / 2 * np.tan(splay)
    pos = _leg_layout(rng, fp, n_legs, inset, margin)
    legs, (bottoms, tops) = _legs(
        pos, z_leg_top, half=half, taper=taper, splay=splay, sides=sides, fp_kind=fp.kind
    )
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs)]
    obstacles = [(_sample_segment(b, t), radius) for b, t in zip(bottoms, tops, strict=True)]

    # Back.
    tb = rng.uniform(0.015, min(0.07, 0.6 * 2 * fp.hy))
    if fp.kind == "ellipse":
        yb = -fp.hy * rng.uniform(0.5, 0.75)
        chord = fp.hx * np.sqrt(max(0.0, 1 - ((abs(yb) + tb / 2) / fp.hy) ** 2))
        bw_max = 2 * (chord - 0.005)
    else:
        yb = -fp.hy + tb / 2 + rng.uniform(0.003, 0.04)
        bw_max = 2 * (fp.hx - (fp.rc if fp.rc > 0 else 0.0) - 0.005)
    has_arms = rng.random() < 0.3
    arm_x = aw = 0.0
    if has_arms:
        aw = rng.uniform(0.012, 0.04)
        arm_x = (fp.hx if fp.kind == "rrect" else 0.8 * fp.hx) - aw - rng.uniform(0.0, 0.03)
        if 2 * (arm_x - aw) - 0.01 > 0.15:
            bw_max = min(bw_max, 2 * (arm_x - aw) - 0.01)
    bw = rng.uniform(0.6, 1.0) * bw_max
    hb = rng.uniform(0.2, 0.75)
    back = _chair_back(rng, bw, tb, hb, yb, seat_top, ts)
    tilt = rng.uniform(0, np.radians(22)) if rng.random() < 0.6 else 0.0
    _rotate_about(back, tilt, (1.0, 0, 0), (0, yb, seat_top))
    parts.append(("back", back))

    # Arms: a bar over each side of the seat on one or two supports.
    if has_arms:
        ha = rng.uniform(0.12, 0.3)
        at = rng.uniform(0.015, 0.045)
        if fp.kind == "rrect":
            y_front = fp.hy - rng.uniform(0.0, 0.08)
        else:
            y_front = 0.45 * fp.hy
        y_rear = yb - tb / 2
        sr = rng.uniform(0.5, 1.0) * aw
        rear_support = rng.random() < 0.4
        for i, sx in enumerate((-1, 1)):
            x = sx * arm_x
            bar = _box((x - aw, y_rear, seat_top + ha - at), (x + aw, y_front, seat_top + ha + at))
            ys = y_front - sr * 1.5
            pieces = [
                bar,
                _strut((x, ys, seat_top - ts / 2), (x, ys, seat_top + ha), sr, sr, sides=sides),
            ]
            if rear_support:
                yr = y_rear + sr * 1.5 + 0.02
                pieces.append(
                    _strut((x, yr, seat_top - ts / 2), (x, yr, seat_top + ha), sr, sr, sides=sides)
                )
            parts.append((f"arm_{i}", _union(pieces)))

    # Stretchers between neighbouring legs.
    if rng.random() < 0.4:
        z_s = rng.uniform(0.12, 0.45) * z_leg_top
        pts = _on_legs(bottoms, tops, z_s)
        r_leg = half * (taper + (1 - taper) * z_s / z_leg_top)
        rs = rng.uniform(0.35, 0.6) * r_leg
        pairs = [(i, (i + 1) % n_legs) for i in range(n_legs)]
        if rng.random() < 0.5:
            keep = rng.random(len(pairs)) < 0.6
            keep[int(rng.integers(len(pairs)))] = True
            pairs = [p for p, k in zip(pairs, keep, strict=True) if k]
        s_sides = int(_choice(rng, (4, 8, 12)))
        for i, (a, b) in enumerate(pairs):
            parts.append(
                (f"stretcher_{i}", _strut(pts[a], pts[b], rs, rs, sides=s_sides, ref=(0, 0, 1.0)))
            )
            obstacles.append((_sample_segment(pts[a], pts[b]), rs * np.sqrt(2)))

    support = _Support(fp, z_leg_top, half, taper, sides, obstacles)
    return parts, support


def _chair_back(rng, bw, tb, hb, yb, seat_top, ts) -> trimesh.Trimesh:
    """A chair back (not yet tilted) centred on x at y = yb, from inside the seat up to
    seat_top + hb: a solid slab, a frame (two posts and a top rail) or slats in a frame."""
    z0, z1 = seat_top - ts / 2, seat_top + hb
    style = _choice(rng, ("slab", "frame", "slats"))
    if style == "slab":
        arch = rng.uniform(0, 0.5) * min(bw / 2, hb / 2) if rng.random() < 0.4 else 0.0
        n = 12
        if arch > 1e-3:
            t = np.linspace(0, np.pi, n)
            top = np.stack([bw / 2 * np.cos(t), z1 - arch + arch * np.sin(t)], 1)
        else:
            top = np.array([[bw / 2, z1], [-bw / 2, z1]])
        prof = np.concatenate([[[-bw / 2, z0], [bw / 2, z0]], top])  # counter-clockwise in (x, z)
        rings = [
            np.stack([prof[:, 0], np.full(len(prof), y), prof[:, 1]], 1)
            for y in (yb - tb / 2, yb + tb / 2)
        ]
        return _loft(np.stack(rings))
    pw = rng.uniform(0.01, min(0.035, bw / 6))
    rh = rng.uniform(0.025, max(0.03, min(0.15, 0.35 * hb)))
    px = bw / 2 - pw
    post_round = rng.random() < 0.35
    pieces = []
    # Pieces overlap without sharing face planes (coplanar faces leave slivers in a union): the
    # posts stop inside the top rail, the rail overhangs the posts, slats start above the posts.
    zp = z1 - rng.uniform(0.2, 0.8) * rh
    for sx in (-1, 1):
        if post_round:
            r = min(pw, tb / 2)
            pieces.append(_strut((sx * px, yb, z0), (sx * px, yb, zp), r, r, sides=12))
        else:
            pieces.append(_box((sx * px - pw, yb - tb / 2, z0), (sx * px + pw, yb + tb / 2, zp)))
    rail_t = tb * rng.uniform(0.6, 0.97)
    hang = bw / 2 + rng.uniform(0.002, 0.03)
    pieces.append(_box((-hang, yb - rail_t / 2, z1 - rh), (hang, yb + rail_t / 2, z1)))
    post_half = min(pw, tb / 2) if post_round else pw
    inner = px - post_half * 0.5  # slats and rails reach halfway into the posts
    if style == "frame" and rng.random() < 0.4 and hb - rh > 0.1:
        zm = seat_top + rng.uniform(0.3, 0.6) * (hb - rh)
        mh = rng.uniform(0.02, 0.5) * rh + 0.01
        pieces.append(
            _box((-inner, yb - rail_t / 2, zm - mh / 2), (inner, yb + rail_t / 2, zm + mh / 2))
        )
    if style == "slats":
        st = tb * rng.uniform(0.3, 0.8)
        if rng.random() < 0.6:  # vertical slats
            k = int(rng.integers(1, 7))
            gap_total = 2 * (px - post_half)
            sw = min(rng.uniform(0.008, 0.05), 0.8 * gap_total / (k + 1))
            xs = (np.arange(k) + 1) / (k + 1) * gap_total - (px - post_half)
            for x in xs:
                pieces.append(
                    _box(
                        (x - sw / 2, yb - st / 2, z0 + 0.3 * ts),
                        (x + sw / 2, yb + st / 2, z1 - rh / 2),
                    )
                )
        else:  # horizontal slats
            k = int(rng.integers(1, 5))
            span = hb - rh - 0.02
            sh = min(rng.uniform(0.01, 0.05), 0.8 * span / (k + 1))
            zs = seat_top + 0.01 + (np.arange(k) + 1) / (k + 1) * span
            for z in zs:
                pieces.append(
                    _box((-inner, yb - st / 2, z - sh / 2), (inner, yb + st / 2, z + sh / 2))
                )
    return _union(pieces)


# ----------------------------------------------------------------------------------------------
# Tables.


def _star(k: int, length: float, width: float, rot: float, z: float) -> np.ndarray:
    """Ring ``[3k, 3]`` at height z: k radial feet of ``width`` reaching ``length`` from the
    origin (a star-shaped polygon, counter-clockwise)."""
    pts = []
    inner = width / 2 / np.sin(np.pi / k)
    for i in range(k):
        a = rot + 2 * np.pi * i / k
        d, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        mid = a + np.pi / k
        pts += [
            d * length - n * width / 2,
            d * length + n * width / 2,
            inner * np.array([np.cos(mid), np.sin(mid)]),
        ]
    pts = np.array(pts)
    return np.concatenate([pts, np.full((len(pts), 1), z)], 1)


def _table(rng):
    top_kind = _choice(rng, ("box", "rounded", "round"), p=(0.45, 0.2, 0.35))
    if top_kind == "round":
        r = rng.uniform(0.25, 0.65)
        fp = _Footprint("ellipse", r, r * (1.0 if rng.random() < 0.6 else rng.uniform(0.55, 1.0)))
    else:
        hx = rng.uniform(0.25, 1.0)
        hy = rng.uniform(0.2, 0.6)
        rc = rng.uniform(0.05, 0.5) * min(hx, hy) if top_kind == "rounded" else 0.0
        fp = _Footprint("rrect", hx, hy, rc)
    tt = rng.uniform(0.015, 0.08)
    height = rng.uniform(0.35, 1.1)
    bottom = height - tt
    bevel = rng.uniform(0, 0.5) * tt if rng.random() < 0.3 else 0.0
    parts = [("top", _slab(fp.outline, bottom, height, bevel))]
    z_attach = bottom + tt / 2

    p_pedestal = 0.5 if fp.kind == "ellipse" else 0.15
    if rng.random() < p_pedestal:
        rcol = rng.uniform(0.025, 0.11)
        rcol = min(rcol, 0.35 * min(fp.hx, fp.hy))
        # Base radius from the top's mean size (a long narrow top still gets a stable base).
        rb = min(rng.uniform(0.45, 0.9) * np.sqrt(fp.hx * fp.hy), 0.95 * max(fp.hx, fp.hy))
        bt = rng.uniform(0.015, 0.06)
        sides = int(_choice(rng, (4, 8, 12, 16, 24, 32)))
        if rng.random() < 0.5:  # disc base, possibly domed
            base_fp = _Footprint("ellipse", rb, rb)
            dome = rng.uniform(0, 0.6) * bt if rng.random() < 0.5 else 0.0
            base = _slab(
                lambda inset: base_fp.outline(inset, n=max(sides, 16)),
                0.0,
                bt,
                min(dome, 0.6 * (rb - rcol)),
            )
        else:  # radial feet
            k = int(rng.integers(3, 6))
            fw = min(rng.uniform(0.015, 0.05), 0.6 * rb * np.sin(np.pi / k))
            rot = rng.uniform(0, 2 * np.pi)
            base = _loft(np.stack([_star(k, rb, fw, rot, z) for z in (0, bt)]))
        col_taper = rng.uniform(0.6, 1.6) if rng.random() < 0.5 else 1.0
        col_taper = min(col_taper, 0.9 * rb / rcol)  # the column's foot stays on the base
        column = _strut((0, 0, bt / 2), (0, 0, z_attach), rcol * col_taper, rcol, sides=sides)
        parts += [("pedestal", column), ("base", base)]
        col_radius = rcol * max(col_taper, 1.0) * (np.sqrt(2) if sides == 4 else 1.0)
        obstacles = [(_sample_segment((0, 0, 0), (0, 0, z_attach)), col_radius)]
        support = _Support(
            fp,
            z_attach,
            rng.uniform(0.012, 0.035),
            1.0,
            int(_choice(rng, (4, 12))),
            obstacles,
            keep_out_radius=rb,
        )
        return parts, support

    n_legs = 4 if fp.kind == "rrect" and rng.random() < 0.85 else int(_choice(rng, (3, 4)))
    sides = int(_choice(rng, (4, 6, 8, 12, 16, 24), p=(0.4, 0.05, 0.1, 0.15, 0.15, 0.15)))
    half = rng.uniform(0.012, 0.05)
    taper = rng.uniform(0.4, 1.0) if rng.random() < 0.4 else 1.0
    radius = half * (np.sqrt(2) if sides == 4 else 1.0)
    splay = 0.0
    if rng.random() < 0.3:
        splay = min(
            rng.uniform(np.radians(2), np.radians(12)), np.arcsin(min(1.0, 0.35 * tt / radius))
        )
    inset = rng.uniform(0.0, 0.3) * min(fp.hx, fp.hy)
    margin = radius + 0.004 + tt / 2 * np.tan(splay)
    pos = _leg_layout(rng, fp, n_legs, inset, margin)
    legs, (bottoms, tops) = _legs(
        pos, z_attach, half=half, taper=taper, splay=splay, sides=sides, fp_kind=fp.kind
    )
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs)]
    obstacles = [(_sample_segment(b, t), radius) for b, t in zip(bottoms, tops, strict=True)]

    if rng.random() < 0.5:  # aprons: boards under the top between neighbouring legs
        ah = rng.uniform(0.03, 0.15) * min(1.0, bottom / 0.4)
        r_leg = half * (taper + (1 - taper) * (bottom - ah) / z_attach)
        at = rng.uniform(0.25, 0.6) * r_leg
        z_mid = bottom - ah / 2 + tt * 0.2
        pts = _on_legs(bottoms, tops, z_mid)
        for i in range(n_legs):
            a, b = pts[i], pts[(i + 1) % n_legs]
            apron = _strut(
                a,
                b,
                ah / 2 + tt * 0.2,
                ah / 2 + tt * 0.2,
                sides=4,
                ref=(0, 0, 1.0),
                aspect=at / (ah / 2 + tt * 0.2),
            )
            parts.append((f"apron_{i}", apron))
            obstacles.append((_sample_segment(a, b), at))
    if rng.random() < 0.3:  # lower shelf through the legs
        z_sh = rng.uniform(0.08, 0.35) * bottom
        sh = rng.uniform(0.012, 0.04)
        pts = _on_legs(bottoms, tops, z_sh)[:, :2]
        grow = 1.0 + rng.uniform(0.0, 1.0) * radius / np.linalg.norm(pts, axis=1, keepdims=True)
        poly = pts * grow
        rings = [
            np.concatenate([poly, np.full((len(poly), 1), z)], 1)
            for z in (z_sh - sh / 2, z_sh + sh / 2)
        ]
        parts.append(("shelf", _loft(np.stack(rings))))
    support = _Support(fp, z_attach, half, taper, sides, obstacles)
    return parts, support


# ----------------------------------------------------------------------------------------------
# Mugs.


@dataclasses.dataclass
class _MugBody:
    height: float
    r_bottom: float
    r_top: float
    bulge: float
    wall: float
    floor: float

    def r_out(self, z):
        f = np.asarray(z) / self.height
        return self.r_bottom + (self.r_top - self.r_bottom) * f + self.bulge * np.sin(np.pi * f)


def _mug_body(rng) -> tuple[_MugBody, trimesh.Trimesh]:
    h = rng.uniform(0.07, 0.16)
    rb = rng.uniform(0.028, 0.06)
    rt = rb * rng.uniform(0.7, 1.4)
    bulge = rng.uniform(-0.08, 0.15) * rb if rng.random() < 0.35 else 0.0
    wall = min(rng.uniform(0.0025, 0.01), 0.2 * min(rb, rt))
    floor = rng.uniform(0.003, 0.015)
    body = _MugBody(h, rb, rt, bulge, wall, floor)
    m = 10
    zo = np.linspace(0, h, m)
    chamfer = rng.uniform(0, 0.6) * wall
    outer = np.stack([body.r_out(zo), zo], 1)
    outer[0, 0] -= chamfer
    zi = np.linspace(h, floor, m)
    inner = np.stack([body.r_out(zi) - wall, zi], 1)
    # Counter-clockwise closed profile in (r, z): axis, outside up, rim, inside down, axis.
    profile = np.concatenate([[[0.0, 0.0]], outer, inner, [[0.0, floor]]])
    sections = int(_choice(rng, (16, 24, 32, 48, 64)))
    return body, trimesh.creation.revolve(profile, sections=sections)


def _handle(rng, body: _MugBody, *, style, z_lo, z_hi, reach, tn, tb, azimuth, sides):
    """A handle between heights z_lo < z_hi, reaching ``reach`` beyond the body, rotated to
    ``azimuth``. Returns (mesh, centreline [K, 3], tube radius)."""
    embed = body.wall * 0.5
    x_lo, x_hi = body.r_out(z_lo) - embed, body.r_out(z_hi) - embed
    zs = np.linspace(z_lo, z_hi, 16)
    x_out = body.r_out(zs).max() + reach
    if style == "bar":
        corners = np.array([[x_hi, 0, z_hi], [x_out, 0, z_hi], [x_out, 0, z_lo], [x_lo, 0, z_lo]])
        mesh = _sweep(corners, tn, tb, 4)
        line = np.concatenate(
            [
                _sample_segment((x_hi, 0, z_hi), (x_out, 0, z_hi), 12),
                _sample_segment((x_out, 0, z_hi), (x_out, 0, z_lo), 12),
                _sample_segment((x_out, 0, z_lo), (x_lo, 0, z_lo), 12),
            ]
        )
        radius = float(np.hypot(tn, tb))
    else:
        phi0 = rng.uniform(np.pi / 2, np.radians(125))
        zc = (z_lo + z_hi) / 2
        bz = (z_hi - z_lo) / 2 / np.sin(phi0)
        ax = rng.uniform(0.5, 1.0) * reach
        # The tube must not fold over itself: radius below 2/3 of the arc's smallest curvature
        # radius, min(ax, bz)^2 / max(ax, bz).
        limit = min(ax, bz) ** 2 / max(ax, bz) / 1.5
        if tn > limit:
            tn, tb = limit, tb * limit / tn
        cx = x_out - ax
        x_end_min = max(x_lo, x_hi)
        if cx + ax * np.cos(phi0) < x_end_min:
            cx = x_end_min - ax * np.cos(phi0)
        phi = np.linspace(phi0, -phi0, 40)
        arc = np.stack([cx + ax * np.cos(phi), np.zeros_like(phi), zc + bz * np.sin(phi)], 1)

        def extension(end, d, x_goal):
            # Continue straight along d from the arc end until x reaches x_goal.
            if end[0] <= x_goal + 1e-4:
                return np.zeros((0, 3))
            length = (end[0] - x_goal) / max(-d[0], 1e-3)
            k = max(2, int(np.ceil(length / (0.5 * tn))))
            return end + d * np.linspace(length, 0, k, endpoint=False)[:, None]

        d_hi = np.array([-ax * np.sin(phi0), 0, bz * np.cos(phi0)])
        d_lo = np.array([-ax * np.sin(phi0), 0, -bz * np.cos(phi0)])
        ext_hi = extension(arc[0], d_hi / np.linalg.norm(d_hi), x_hi)
        ext_lo = extension(arc[-1], d_lo / np.linalg.norm(d_lo), x_lo)[::-1]
        line = np.concatenate([ext_hi, arc, ext_lo])
        mesh = _sweep(line, tn, tb, sides)
        radius = max(tn, tb)
    rot = trimesh.transformations.rotation_matrix(azimuth, (0, 0, 1.0))
    mesh.apply_transform(rot)
    line = trimesh.transform_points(line, rot)
    return mesh, line, radius


def _handle_params(rng, body: _MugBody, span_range):
    h = body.height
    tn = rng.uniform(0.003, 0.01) * h / 0.1
    span = rng.uniform(*span_range) * h
    lo_min, hi_max = body.floor + tn + 0.004, h - tn - 0.004
    span = min(span, 0.999 * (hi_max - lo_min))
    z_lo = rng.uniform(lo_min, hi_max - span)
    reach = min(rng.uniform(0.18, 0.5) * h, 0.9 * span + 0.05 * h)  # no long flat loops
    # Keep the arc's inner curvature radius above 1.5 tube radii.
    tn = min(tn, 0.25 * span)
    tb = tn * rng.uniform(0.6, 1.8)
    return dict(z_lo=z_lo, z_hi=z_lo + span, reach=reach, tn=tn, tb=tb)


def _attaches(body: trimesh.Trimesh, handle: trimesh.Trimesh) -> bool:
    """The handle is a clean part and body + handle unite into one watertight solid (a tube
    grazing the curved wall can otherwise leave a sliver island)."""
    if mesh_problems(handle):
        return False
    union = trimesh.boolean.union([body, handle], engine="manifold")
    return union.is_watertight and solid_bodies(union) == 1


def _mug(rng):
    body, mesh = _mug_body(rng)
    style = _choice(rng, ("arc", "bar"), p=(0.7, 0.3))
    sides = int(_choice(rng, (8, 12, 16, 24)))
    for _ in range(20):
        params = _handle_params(rng, body, (0.35, 0.8))
        handle, line, radius = _handle(rng, body, style=style, azimuth=0.0, sides=sides, **params)
        if _attaches(mesh, handle):
            break
    else:
        raise RuntimeError("could not attach a mug handle (should not happen)")
    parts = [("body", mesh), ("handle_0", handle)]
    support = dict(body=body, mesh=mesh, style=style, sides=sides, obstacles=[(line, radius)])
    return parts, support


def _extra_handles(rng, support: dict, count: int):
    body = support["body"]
    obstacles = list(support["obstacles"])
    parts = []
    for j in range(count):
        span_hi = 0.8
        for attempt in range(1000):
            if attempt and attempt % 100 == 0:
                span_hi = max(0.2, span_hi * 0.8)
            params = _handle_params(rng, body, (0.15, span_hi))
            if attempt >= 300:
                params["tn"] *= 0.6
                params["tb"] *= 0.6
            style = support["style"] if rng.random() < 0.7 else _choice(rng, ("arc", "bar"))
            mesh, line, radius = _handle(
                rng,
                body,
                style=style,
                azimuth=rng.uniform(0, 2 * np.pi),
                sides=support["sides"],
                **params,
            )
            if _clearance(line, radius, obstacles) >= 0.003 * body.height / 0.1 and _attaches(
                support["mesh"], mesh
            ):
                break
        else:
            raise RuntimeError("could not place a redundant handle (should not happen)")
        parts.append((f"handle_{1 + j}", mesh))
        obstacles.append((line, radius))
    return parts


# ----------------------------------------------------------------------------------------------
# Public API.

_BUILDERS = {"chair": _chair, "table": _table, "mug": _mug}


def generate(label: str, seed: int, *, extra_parts: int = 0) -> PartedObject:
    """One procedural object of class ``label``, deterministic in ``seed``.

    Args:
      label: one of ``CLASSES``.
      seed: a non-negative integer.
      extra_parts: number of redundant legs (chair, table) or handles (mug) pasted where they do
        not change the class (the seed's out-of-distribution variants); 0 for the plain object.
    Returns:
      a PartedObject whose first parts are those of ``generate(label, seed)``.
    """
    if label not in _BUILDERS:
        raise ValueError(f"unknown class {label!r}; expected one of {CLASSES}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if int(extra_parts) != extra_parts or extra_parts < 0:
        raise ValueError(f"extra_parts must be a non-negative integer, got {extra_parts!r}")
    class_id = CLASSES.index(label)
    rng = np.random.default_rng([int(seed), class_id])
    parts, support = _BUILDERS[label](rng)
    if extra_parts:
        extra_rng = np.random.default_rng([int(seed), class_id, 1])
        if label == "mug":
            parts += _extra_handles(extra_rng, support, int(extra_parts))
        else:
            z_floor = float(min(m.bounds[0, 2] for _, m in parts))
            start = sum(1 for n, _ in parts if n.startswith("leg_"))
            parts += _extra_legs(extra_rng, support, int(extra_parts), z_floor, start)
    n_base = len(parts) - int(extra_parts)
    transform = _normalisation([m for _, m in parts[:n_base]])
    name = f"{label}-{int(seed):05d}" + (f"-ood{int(extra_parts)}" if extra_parts else "")
    meshes = []
    for part_name, mesh in parts:
        mesh.apply_transform(transform)
        meshes.append(validate_mesh(mesh, where=f"{name}/{part_name}"))
    return PartedObject(label, tuple(n for n, _ in parts), tuple(meshes), name)


def generate_many(label: str, count: int, seed: int, *, ood: bool = False) -> list[PartedObject]:
    """``count`` objects; object i uses a seed derived from ``(seed, i)``. With ``ood=True`` each
    gets ``extra_parts`` drawn uniformly from 1..6 (also derived from ``(seed, i)``)."""
    if int(count) != count or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    out = []
    for i in range(int(count)):
        obj_seed = object_seed(seed, i)
        extra = ood_extra_parts(seed, i) if ood else 0
        out.append(generate(label, obj_seed, extra_parts=extra))
    return out


def object_seed(seed: int, index: int) -> int:
    """The seed ``generate_many(.., seed)`` uses for its object ``index``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def ood_extra_parts(seed: int, index: int) -> int:
    """The ``extra_parts`` (1..6) ``generate_many(.., seed, ood=True)`` gives object ``index``."""
    return int(np.random.default_rng([int(seed), int(index), 7]).integers(1, 7))


def check_generators(labels=CLASSES, seeds=range(1000), *, extra_parts: int = 0) -> list[str]:
    """Problems found over ``seeds``: a part that is not a clean solid (``mesh_problems``) or a
    union of parts (manifold engine) that is not one watertight body. Empty list when all pass.
    ``extra_parts < 0`` cycles 1..6 extra parts over the seeds."""
    problems = []
    for label in labels:
        for seed in seeds:
            extra = (seed % 6 + 1) if extra_parts < 0 else extra_parts
            obj = generate(label, seed, extra_parts=extra)
            for part, mesh in zip(obj.part_names, obj.meshes, strict=True):
                problems += [f"{obj.name}/{part}: {p}" for p in mesh_problems(mesh)]
            union = trimesh.boolean.union(list(obj.meshes), engine="manifold")
            bodies = solid_bodies(union)
            if not union.is_watertight or bodies != 1:
                problems.append(
                    f"{obj.name}: union watertight={union.is_watertight} bodies={bodies}"
                )
    return problems


if __name__ == "__main__":
    import argparse
    import time

    parser = argparse.ArgumentParser(description="Check the generators over consecutive seeds.")
    parser.add_argument("--seeds", type=int, default=1000)
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--labels", default=",".join(CLASSES))
    parser.add_argument("--extra-parts", type=int, default=0, help="-1: cycle 1..6")
    args = parser.parse_args()
    for label in args.labels.split(","):
        t0 = time.perf_counter()
        seeds = range(args.start, args.start + args.seeds)
        found = check_generators((label,), seeds, extra_parts=args.extra_parts)
        print(
            f"{label}: seeds {seeds.start}..{seeds.stop - 1} extra_parts={args.extra_parts}: "
            f"{len(found)} problems, {time.perf_counter() - t0:.1f} s"
        )
        for line in found[:20]:
            print("  ", line)
