"""Procedural chairs: a seat on legs, a back, optional arms and stretchers.

A chair faces +y (its back is at -y). Part names: ``seat, leg_*, back, arm_*, stretcher_*``;
with ``chair(rng, split_back=True)`` (the "real" variety) a framed back is
``back_post_0, back_post_1, back_rail, back_midrail, back_slat_*`` instead of ``back``.
The OOD variant adds redundant legs under the seat (``legs.extra_legs``).

Each helper draws from the one ``rng`` in the order the original single function did, so a
seed gives the same chair bit for bit; the order is part of the generator's contract.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from repair_jax.data.legs import Footprint, LegRanges, LegSet, Support, draw_legs, on_legs
from repair_jax.data.primitives import (
    box,
    choice,
    loft,
    rotate_about,
    sample_segment,
    slab,
    strut,
    union,
)

LEG_RANGES = LegRanges(
    half=(0.011, 0.04), taper=(0.45, 1.0), splay_p=0.45, splay_deg=(3, 14), inset=0.25
)


@dataclasses.dataclass(frozen=True)
class _Seat:
    """The seat slab: its footprint, thickness and top/bottom heights."""

    footprint: Footprint
    thickness: float
    top: float
    bottom: float


@dataclasses.dataclass(frozen=True)
class _BackSize:
    """A back's width, thickness, height above the seat, y position and the seat it sits in."""

    width: float
    thickness: float
    height: float
    y: float
    seat_top: float
    seat_thickness: float

    @property
    def z0(self) -> float:  # the back starts inside the seat
        return self.seat_top - self.seat_thickness / 2

    @property
    def z1(self) -> float:
        return self.seat_top + self.height


def chair(rng, *, split_back: bool = False) -> tuple[list, Support]:
    """One chair from ``rng``: ``(parts [(name, mesh)], support for the OOD extra legs)``.

    ``split_back=True`` (the "real" variety, same draws) gives a framed back as separate parts
    (``back_post_0, back_post_1, back_rail, back_midrail, back_slat_*``); a slab back stays
    ``back``."""
    seat, seat_mesh = _seat(rng)
    parts = [("seat", seat_mesh)]
    n_legs = int(choice(rng, (3, 4, 5, 6), p=(0.12, 0.6, 0.14, 0.14)))
    z_leg_top = seat.bottom + seat.thickness / 2
    legs = draw_legs(rng, seat.footprint, n_legs, z_leg_top, seat.thickness, LEG_RANGES)
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs.meshes)]
    parts += _back_and_arms(rng, seat, legs.sides, split_back=split_back)
    obstacles = legs.obstacles
    if rng.random() < 0.4:
        stretchers, stretcher_obstacles = _stretchers(rng, legs, z_leg_top)
        parts += stretchers
        obstacles += stretcher_obstacles
    support = Support(seat.footprint, z_leg_top, legs.half, legs.taper, legs.sides, obstacles)
    return parts, support


def _seat(rng) -> tuple[_Seat, trimesh.Trimesh]:
    """Footprint (box, rounded or round), thickness, height and bevel of the seat."""
    seat_kind = choice(rng, ("box", "rounded", "round"), p=(0.45, 0.3, 0.25))
    if seat_kind == "round":
        r = rng.uniform(0.18, 0.32)
        fp = Footprint("ellipse", r * rng.uniform(0.9, 1.1), r * rng.uniform(0.9, 1.1))
    else:
        hx, hy = rng.uniform(0.17, 0.34), rng.uniform(0.16, 0.33)
        rc = rng.uniform(0.1, 0.45) * min(hx, hy) if seat_kind == "rounded" else 0.0
        fp = Footprint("rrect", hx, hy, rc)
    ts = rng.uniform(0.02, 0.1)
    seat_top = rng.uniform(0.3, 0.8)
    seat_bottom = seat_top - ts
    bevel = rng.uniform(0, 0.4) * ts if rng.random() < 0.4 else 0.0
    return _Seat(fp, ts, seat_top, seat_bottom), slab(fp.outline, seat_bottom, seat_top, bevel)


def _back_and_arms(rng, seat: _Seat, sides: int, *, split_back: bool = False) -> list:
    """The back (tilted) and, with probability 0.3, two arms; the arms' positions are drawn
    before the back's width, which they may narrow. ``split_back``: see :func:`chair`."""
    fp = seat.footprint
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
    size = _BackSize(bw, tb, hb, yb, seat.top, seat.thickness)
    if split_back:
        parts = chair_back_pieces(rng, size)
    else:
        parts = [("back", chair_back(rng, size))]
    tilt = rng.uniform(0, np.radians(22)) if rng.random() < 0.6 else 0.0
    for _, mesh in parts:
        rotate_about(mesh, tilt, (1.0, 0, 0), (0, yb, seat.top))
    if has_arms:
        parts += _arms(rng, seat, arm_x, aw, yb - tb / 2, sides)
    return parts


def _arms(rng, seat: _Seat, arm_x: float, aw: float, y_rear: float, sides: int) -> list:
    """A bar over each side of the seat (at x = +-arm_x, half-width aw) on one or two supports."""
    fp, seat_top, ts = seat.footprint, seat.top, seat.thickness
    ha = rng.uniform(0.12, 0.3)
    at = rng.uniform(0.015, 0.045)
    if fp.kind == "rrect":
        y_front = fp.hy - rng.uniform(0.0, 0.08)
    else:
        y_front = 0.45 * fp.hy
    sr = rng.uniform(0.5, 1.0) * aw
    rear_support = rng.random() < 0.4
    parts = []
    for i, sx in enumerate((-1, 1)):
        x = sx * arm_x
        bar = box((x - aw, y_rear, seat_top + ha - at), (x + aw, y_front, seat_top + ha + at))
        ys = y_front - sr * 1.5
        pieces = [
            bar,
            strut((x, ys, seat_top - ts / 2), (x, ys, seat_top + ha), sr, sr, sides=sides),
        ]
        if rear_support:
            yr = y_rear + sr * 1.5 + 0.02
            pieces.append(
                strut((x, yr, seat_top - ts / 2), (x, yr, seat_top + ha), sr, sr, sides=sides)
            )
        parts.append((f"arm_{i}", union(pieces)))
    return parts


def _stretchers(rng, legs: LegSet, z_leg_top: float) -> tuple[list, list]:
    """Bars between neighbouring legs (all pairs or a random non-empty subset):
    ``(parts, obstacles)``."""
    n_legs = len(legs.meshes)
    z_s = rng.uniform(0.12, 0.45) * z_leg_top
    pts = on_legs(legs.bottoms, legs.tops, z_s)
    r_leg = legs.half * (legs.taper + (1 - legs.taper) * z_s / z_leg_top)
    rs = rng.uniform(0.35, 0.6) * r_leg
    pairs = [(i, (i + 1) % n_legs) for i in range(n_legs)]
    if rng.random() < 0.5:
        keep = rng.random(len(pairs)) < 0.6
        keep[int(rng.integers(len(pairs)))] = True
        pairs = [p for p, k in zip(pairs, keep, strict=True) if k]
    s_sides = int(choice(rng, (4, 8, 12)))
    parts, obstacles = [], []
    for i, (a, b) in enumerate(pairs):
        parts.append(
            (f"stretcher_{i}", strut(pts[a], pts[b], rs, rs, sides=s_sides, ref=(0, 0, 1.0)))
        )
        obstacles.append((sample_segment(pts[a], pts[b]), rs * np.sqrt(2)))
    return parts, obstacles


def chair_back(rng, size: _BackSize) -> trimesh.Trimesh:
    """A chair back (not yet tilted) centred on x at y = size.y, from inside the seat up to
    seat_top + height: a solid slab, a frame (two posts and a top rail) or slats in a frame."""
    return union(mesh for _, mesh in chair_back_pieces(rng, size))


def chair_back_pieces(rng, size: _BackSize) -> list:
    """The pieces of :func:`chair_back` (same draws) as named parts: ``[("back", slab)]`` or
    ``back_post_0, back_post_1, back_rail`` and maybe ``back_midrail`` or ``back_slat_*``;
    each piece is a closed box or strut overlapping its neighbours."""
    style = choice(rng, ("slab", "frame", "slats"))
    if style == "slab":
        return [("back", _slab_back(rng, size))]
    return _framed_back(rng, size, style)


def _slab_back(rng, size: _BackSize) -> trimesh.Trimesh:
    """A solid board, its top edge arched with probability 0.4."""
    bw, tb, hb, yb, z0, z1 = size.width, size.thickness, size.height, size.y, size.z0, size.z1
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
    return loft(np.stack(rings))


def _framed_back(rng, size: _BackSize, style: str) -> list:
    """Two posts and a top rail; a "frame" may get a middle rail, "slats" get slats: the
    pieces as ``[(name, mesh)]``."""
    bw, tb, hb, yb, z0, z1 = size.width, size.thickness, size.height, size.y, size.z0, size.z1
    pw = rng.uniform(0.01, min(0.035, bw / 6))
    rh = rng.uniform(0.025, max(0.03, min(0.15, 0.35 * hb)))
    px = bw / 2 - pw
    post_round = rng.random() < 0.35
    pieces = []
    # Pieces overlap without sharing face planes (coplanar faces leave slivers in a union): the
    # posts stop inside the top rail, the rail overhangs the posts, slats start above the posts.
    zp = z1 - rng.uniform(0.2, 0.8) * rh
    for i, sx in enumerate((-1, 1)):
        if post_round:
            r = min(pw, tb / 2)
            post = strut((sx * px, yb, z0), (sx * px, yb, zp), r, r, sides=12)
        else:
            post = box((sx * px - pw, yb - tb / 2, z0), (sx * px + pw, yb + tb / 2, zp))
        pieces.append((f"back_post_{i}", post))
    rail_t = tb * rng.uniform(0.6, 0.97)
    hang = bw / 2 + rng.uniform(0.002, 0.03)
    pieces.append(
        ("back_rail", box((-hang, yb - rail_t / 2, z1 - rh), (hang, yb + rail_t / 2, z1)))
    )
    post_half = min(pw, tb / 2) if post_round else pw
    inner = px - post_half * 0.5  # slats and rails reach halfway into the posts
    if style == "frame" and rng.random() < 0.4 and hb - rh > 0.1:
        zm = size.seat_top + rng.uniform(0.3, 0.6) * (hb - rh)
        mh = rng.uniform(0.02, 0.5) * rh + 0.01
        midrail = box((-inner, yb - rail_t / 2, zm - mh / 2), (inner, yb + rail_t / 2, zm + mh / 2))
        pieces.append(("back_midrail", midrail))
    if style == "slats":
        slats = _slats(rng, size, px - post_half, inner, rh)
        pieces += [(f"back_slat_{i}", m) for i, m in enumerate(slats)]
    return pieces


def _slats(rng, size: _BackSize, gap_half: float, inner: float, rh: float) -> list:
    """Vertical slats across the ``2 * gap_half`` between the posts, or horizontal slats
    reaching ``inner`` into them, below a top rail of height ``rh``."""
    tb, hb, yb, z0, z1 = size.thickness, size.height, size.y, size.z0, size.z1
    st = tb * rng.uniform(0.3, 0.8)
    pieces = []
    if rng.random() < 0.6:  # vertical slats
        k = int(rng.integers(1, 7))
        gap_total = 2 * gap_half
        sw = min(rng.uniform(0.008, 0.05), 0.8 * gap_total / (k + 1))
        xs = (np.arange(k) + 1) / (k + 1) * gap_total - gap_half
        for x in xs:
            pieces.append(
                box(
                    (x - sw / 2, yb - st / 2, z0 + 0.3 * size.seat_thickness),
                    (x + sw / 2, yb + st / 2, z1 - rh / 2),
                )
            )
    else:  # horizontal slats
        k = int(rng.integers(1, 5))
        span = hb - rh - 0.02
        sh = min(rng.uniform(0.01, 0.05), 0.8 * span / (k + 1))
        zs = size.seat_top + 0.01 + (np.arange(k) + 1) / (k + 1) * span
        for z in zs:
            pieces.append(box((-inner, yb - st / 2, z - sh / 2), (inner, yb + st / 2, z + sh / 2)))
    return pieces
