"""Procedural mugs: a revolved body and one or more handles.

A mug's first handle points along +x. Part names: ``body, handle_*``; ``real_mug`` (the
"real" variety) adds D, angular and ring handles, bottomless tube bodies and ``bottom``. The
OOD variant adds handles at other azimuths and heights (``extra_handles``), clear of the other
handles.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from repair_jax.data.legs import Footprint
from repair_jax.data.primitives import choice, clearance, sample_segment, slab, sweep
from repair_jax.objects import mesh_problems, solid_bodies


@dataclasses.dataclass
class MugBody:
    """A mug body's profile: ``r_out(z)`` is the outer radius at height z (linear from
    ``r_bottom`` to ``r_top`` plus a ``bulge``); ``wall`` and ``floor`` are thicknesses."""

    height: float
    r_bottom: float
    r_top: float
    bulge: float
    wall: float
    floor: float

    def r_out(self, z):
        f = np.asarray(z) / self.height
        return self.r_bottom + (self.r_top - self.r_bottom) * f + self.bulge * np.sin(np.pi * f)


def _mug_body(rng, *, floor_kind: str = "closed") -> tuple[MugBody, trimesh.Trimesh]:
    """The body's profile and its mesh: a revolved, closed profile with a floor
    (``floor_kind="closed"``) or, with the same draws, a thick-walled tube without a floor
    (``"open"``; a closed solid of genus 1, the watertight stand-in of a bottomless cup)."""
    h = rng.uniform(0.07, 0.16)
    rb = rng.uniform(0.028, 0.06)
    rt = rb * rng.uniform(0.7, 1.4)
    bulge = rng.uniform(-0.08, 0.15) * rb if rng.random() < 0.35 else 0.0
    wall = min(rng.uniform(0.0025, 0.01), 0.2 * min(rb, rt))
    floor = rng.uniform(0.003, 0.015)
    body = MugBody(h, rb, rt, bulge, wall, floor)
    m = 10
    zo = np.linspace(0, h, m)
    chamfer = rng.uniform(0, 0.6) * wall
    outer = np.stack([body.r_out(zo), zo], 1)
    outer[0, 0] -= chamfer
    if floor_kind == "open":
        zi = np.linspace(h, 0.0, m)
        inner = np.stack([body.r_out(zi) - wall, zi], 1)
        # Counter-clockwise closed loop in (r, z): outside up, rim, inside down, back to start.
        profile = np.concatenate([outer, inner, outer[:1]])
    else:
        zi = np.linspace(h, floor, m)
        inner = np.stack([body.r_out(zi) - wall, zi], 1)
        # Counter-clockwise closed profile in (r, z): axis, outside up, rim, inside down, axis.
        profile = np.concatenate([[[0.0, 0.0]], outer, inner, [[0.0, floor]]])
    sections = int(choice(rng, (16, 24, 32, 48, 64)))
    return body, trimesh.creation.revolve(profile, sections=sections)


def _handle(rng, body: MugBody, *, style, z_lo, z_hi, reach, tn, tb, azimuth, sides):
    """A handle between heights z_lo < z_hi, reaching ``reach`` beyond the body, rotated to
    ``azimuth``. Returns (mesh, centreline [K, 3], tube radius)."""
    embed = body.wall * 0.5
    x_lo, x_hi = body.r_out(z_lo) - embed, body.r_out(z_hi) - embed
    zs = np.linspace(z_lo, z_hi, 16)
    x_out = body.r_out(zs).max() + reach
    ends = (x_lo, x_hi, x_out, z_lo, z_hi)
    if style == "bar":
        mesh, line, radius = _bar_handle(ends, tn, tb)
    elif style in SHAPED_HANDLES:
        mesh, line, radius = _shaped_handle(rng, ends, style, tn, tb, sides)
    else:
        mesh, line, radius = _arc_handle(rng, ends, reach, tn, tb, sides)
    rot = trimesh.transformations.rotation_matrix(azimuth, (0, 0, 1.0))
    mesh.apply_transform(rot)
    line = trimesh.transform_points(line, rot)
    return mesh, line, radius


def _bar_handle(ends, tn: float, tb: float):
    """A bent rectangular bar out from (x_hi, z_hi), down at x_out and back in to (x_lo, z_lo),
    in the y = 0 plane: (mesh, centreline [36, 3], radius)."""
    x_lo, x_hi, x_out, z_lo, z_hi = ends
    corners = np.array([[x_hi, 0, z_hi], [x_out, 0, z_hi], [x_out, 0, z_lo], [x_lo, 0, z_lo]])
    mesh = sweep(corners, tn, tb, 4)
    line = np.concatenate(
        [
            sample_segment((x_hi, 0, z_hi), (x_out, 0, z_hi), 12),
            sample_segment((x_out, 0, z_hi), (x_out, 0, z_lo), 12),
            sample_segment((x_out, 0, z_lo), (x_lo, 0, z_lo), 12),
        ]
    )
    return mesh, line, float(np.hypot(tn, tb))


#: Handle shapes of the "real" variety beside the base "arc" and "bar" (a square handle):
#: a "D" (straight outer side, rounded corners), an "angular" trapezoid and a round "ring".
SHAPED_HANDLES = ("D", "angular", "ring")


def _shaped_handle(rng, ends, style: str, tn: float, tb: float, sides: int):
    """A "D", "angular" or "ring" handle swept along a planar path in y = 0 from (x_hi, z_hi)
    out to x_out and back in to (x_lo, z_lo): (mesh, centreline [K, 3], radius)."""
    x_lo, x_hi, x_out, z_lo, z_hi = ends
    x_in = max(x_lo, x_hi)
    if style == "angular":
        cut = rng.uniform(0.15, 0.35) * (z_hi - z_lo)
        corners = np.array([[x_hi, z_hi], [x_out, z_hi - cut], [x_out, z_lo + cut], [x_lo, z_lo]])
        path = np.concatenate(
            [sample_segment(a, b, 10)[:-1] for a, b in zip(corners[:-1], corners[1:], strict=True)]
            + [corners[-1:]]
        )
    else:
        # A rounded rectangle's outer half: corner radius rc, a full half-circle for a ring.
        half = (z_hi - z_lo) / 2
        depth = x_out - x_in
        if style == "ring":
            rc = min(half, depth)
        else:
            rc = rng.uniform(0.3, 0.7) * min(half, depth)
        rc = max(rc, 1.6 * tn)
        zc = (z_lo + z_hi) / 2
        cx = x_out - rc
        top = [[x_hi, z_hi]] + ([[cx, z_hi]] if cx > x_hi + 1e-4 else [])
        t = np.linspace(np.pi / 2, 0, 9)
        upper = np.stack([cx + rc * np.cos(t), zc + half - rc + rc * np.sin(t)], 1)
        lower = np.stack([cx + rc * np.cos(-t[::-1]), zc - half + rc + rc * np.sin(-t[::-1])], 1)
        if half - rc < 1e-4:
            lower = lower[1:]
        bottom = ([[cx, z_lo]] if cx > x_lo + 1e-4 else []) + [[x_lo, z_lo]]
        path = np.concatenate([top, upper, lower, bottom])
    path = np.concatenate([path[:, :1], np.zeros((len(path), 1)), path[:, 1:]], 1)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-6])
    path = path[keep]
    section_sides = 4 if style == "angular" and rng.random() < 0.5 else sides
    return sweep(path, tn, tb, section_sides), path, float(np.hypot(tn, tb))


def _arc_handle(rng, ends, reach: float, tn: float, tb: float, sides: int):
    """An elliptic arc reaching out to x_out, extended straight into the wall at both ends, in
    the y = 0 plane: (mesh, centreline [K, 3], radius). The tube is thinned where it would fold."""
    x_lo, x_hi, x_out, z_lo, z_hi = ends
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
    d_hi = np.array([-ax * np.sin(phi0), 0, bz * np.cos(phi0)])
    d_lo = np.array([-ax * np.sin(phi0), 0, -bz * np.cos(phi0)])
    ext_hi = _extension(arc[0], d_hi / np.linalg.norm(d_hi), x_hi, tn)
    ext_lo = _extension(arc[-1], d_lo / np.linalg.norm(d_lo), x_lo, tn)[::-1]
    line = np.concatenate([ext_hi, arc, ext_lo])
    return sweep(line, tn, tb, sides), line, max(tn, tb)


def _extension(end, d, x_goal: float, tn: float) -> np.ndarray:
    """``[k, 3]`` points continuing straight along unit ``d`` from the arc end ``end [3]``
    until x reaches ``x_goal`` (spaced at most tn / 2; empty when already there)."""
    if end[0] <= x_goal + 1e-4:
        return np.zeros((0, 3))
    length = (end[0] - x_goal) / max(-d[0], 1e-3)
    k = max(2, int(np.ceil(length / (0.5 * tn))))
    return end + d * np.linspace(length, 0, k, endpoint=False)[:, None]


def _handle_params(rng, body: MugBody, span_range) -> dict:
    """Heights, reach and tube half-sizes of a handle spanning ``span_range`` of the height."""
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
    joined = trimesh.boolean.union([body, handle], engine="manifold")
    return joined.is_watertight and solid_bodies(joined) == 1


def mug(rng) -> tuple[list, dict]:
    """One mug from ``rng``: ``(parts [(name, mesh)], support for the OOD extra handles)``."""
    body, mesh = _mug_body(rng)
    style = choice(rng, ("arc", "bar"), p=(0.7, 0.3))
    sides = int(choice(rng, (8, 12, 16, 24)))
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


def real_mug(rng) -> tuple[list, dict]:
    """A mug of the "real" variety: a base-style body or a bottomless tube (on its own, or with
    its floor as a separate part ``bottom``), and a handle of any shape (arc, bar = square, D,
    angular, ring). Parts: ``body, [bottom,] handle_0``."""
    floor_kind = choice(rng, ("closed", "open", "separate"), p=(0.5, 0.2, 0.3))
    body, mesh = _mug_body(rng, floor_kind="closed" if floor_kind == "closed" else "open")
    parts = [("body", mesh)]
    if floor_kind == "separate":
        parts.append(("bottom", _bottom(rng, body)))
    style = choice(rng, ("arc", "bar") + SHAPED_HANDLES, p=(0.2, 0.2, 0.2, 0.2, 0.2))
    sides = int(choice(rng, (8, 12, 16, 24)))
    handle = None
    for attempt in range(40):
        params = _handle_params(rng, body, (0.35, 0.8))
        if attempt >= 20:
            style = "bar"  # always attaches in practice
        handle, line, radius = _handle(rng, body, style=style, azimuth=0.0, sides=sides, **params)
        if _attaches(mesh, handle):
            break
    else:
        raise RuntimeError("could not attach a mug handle (should not happen)")
    parts.append(("handle_0", handle))
    support = dict(body=body, mesh=mesh, style=style, sides=sides, obstacles=[(line, radius)])
    return parts, support


def _bottom(rng, body: MugBody) -> trimesh.Trimesh:
    """A floor disc inside a bottomless tube, raised a little above the floor plane, its rim
    half a wall into the wall at its narrowest (never out through the outside)."""
    z0 = rng.uniform(0.0, 0.3) * body.floor + 1e-3 * body.height
    z1 = z0 + body.floor
    radius = float(np.min(body.r_out(np.linspace(z0, z1, 8)))) - body.wall / 2
    disc = Footprint("ellipse", radius, radius)
    return slab(lambda inset: disc.outline(inset, n=64), z0, z1)


def extra_handles(rng, support: dict, count: int) -> list:
    """``count`` redundant handles at other azimuths and heights, clear of the other handles
    and each attaching cleanly to the body; named from ``handle_1``."""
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
            style = support["style"] if rng.random() < 0.7 else choice(rng, ("arc", "bar"))
            mesh, line, radius = _handle(
                rng,
                body,
                style=style,
                azimuth=rng.uniform(0, 2 * np.pi),
                sides=support["sides"],
                **params,
            )
            if clearance(line, radius, obstacles) >= 0.003 * body.height / 0.1 and _attaches(
                support["mesh"], mesh
            ):
                break
        else:
            raise RuntimeError("could not place a redundant handle (should not happen)")
        parts.append((f"handle_{1 + j}", mesh))
        obstacles.append((line, radius))
    return parts
