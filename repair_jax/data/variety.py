"""The "real" generator variety: the part granularities of meshes made by people.

``shapes.generate(label, seed, variety="real")`` draws, from its own RNG stream
``default_rng([seed, class_id, 2])`` (the base stream ``[seed, class_id]`` is left as it is),
whether the object is the base object (probability 0.5) or a variant:

* chairs: ``split_back`` (a framed back as separate ``back_post_0, back_post_1, back_rail,
  back_midrail, back_slat_*``), ``posts_to_floor`` (rear legs that run up as the back posts,
  ``back_post_0/1`` from the floor to the top rail, front legs ``leg_0/1``, a ``back`` panel or
  ``back_slat_*``), ``office`` (a seat on a ``column`` and a 5-star ``base``, or both as one
  ``base``), ``stool`` (no back; round or square seat, 3-4 legs, maybe a ``foot_ring`` or
  ``stretcher_*``), ``regranulate`` (the base chair, then merges and splits);
* tables: ``stretchers`` (``stretcher_*`` between the legs), ``boards`` (the top as boards
  ``top.0, top.1, ...``), ``round`` (a round or oval top on legs), ``regranulate``;
* mugs: ``real_mug`` (``mugs.real_mug``: D, angular, ring, square or arc handles; a bottomless
  tube body, alone or with a separate ``bottom``), ``regranulate``.

``variety="real2"`` draws the same way from the longer kind lists of ``KINDS_BY_VARIETY``:
chairs add ``squat_stool`` (a seat about as wide as the stool is high, on thick legs that mostly
splay: a real 3-leg stool the shipped classifier had called a table), tables add
``floor_plate`` (a thin ``floor_plate`` under the feet, as a mesh exported with its base or
floor plate has). ``variety="real3"`` adds, for chairs, ``seat_rails`` (four legs joined just
under the seat by ``rail_*``: all round, the two sides or front and back; seat rails a real
wooden chair has) and ``club`` (an upholstered armchair: one ``shell`` of arms and back frame, a
``seat_cushion`` and a ``back_cushion`` inside it, on a ``base`` and four short ``leg_*``).
``"real"`` and ``"real2"`` are kept as they were, for the datasets and checkpoints made with them.

Every variant but ``regranulate`` may then, with probability 0.25 each, get merges and splits
(``regranulate`` gets at least one): a merge unites two touching parts into one part named
``a+b``; a split cuts a long part (``leg_*``, ``stretcher_*``, ``apron_*``, ``back_post_*``,
rails, slats, ``column``, ``pedestal``, ``handle_*``) across its longest extent into two
overlapping pieces ``name.0, name.1``. A mug keeps at least two parts.
"""

from __future__ import annotations

import re

import numpy as np
import trimesh

from repair_jax.data import chairs, mugs, tables
from repair_jax.data.legs import Footprint, LegRanges, Support, draw_legs, on_legs
from repair_jax.data.primitives import (
    box,
    choice,
    loft,
    rotate_about,
    sample_segment,
    slab,
    strut,
    sweep,
    union,
)
from repair_jax.objects import mesh_problems, solid_bodies

#: The generator varieties (``shapes.generate(..., variety=)``).
VARIETIES = ("base", "real", "real2", "real3")

KINDS = {
    "chair": ("split_back", "posts_to_floor", "office", "stool", "regranulate"),
    "table": ("stretchers", "boards", "round", "regranulate"),
    "mug": ("real_mug", "regranulate"),
}
#: ``"real2"``: the kinds of ``"real"`` (objects of a kind drawn as in ``"real"``) plus squat
#: stools (a wide seat on thick, splayed legs: a stool, not a side table) and tables on a thin
#: floor plate. A variety of its own so that ``"real"`` objects, and the datasets and
#: checkpoints made from them, stay as they were.
KINDS_BY_VARIETY = {
    "real": KINDS,
    "real2": {
        "chair": KINDS["chair"] + ("squat_stool",),
        "table": KINDS["table"] + ("floor_plate",),
        "mug": KINDS["mug"],
    },
    "real3": {
        "chair": KINDS["chair"] + ("squat_stool", "seat_rails", "club"),
        "table": KINDS["table"] + ("floor_plate",),
        "mug": KINDS["mug"],
    },
}
P_BASE = 0.5
P_MERGE = 0.25
P_SPLIT = 0.25

_SPLITTABLE = re.compile(
    r"(leg|stretcher|apron|rail|back_post|back_slat|handle)_\d+|back_rail|back_midrail|column"
    r"|pedestal"
)


def real(
    label: str, rng, variant_rng, base_builder, kinds: dict = KINDS
) -> tuple[list, object, str]:
    """``(parts, support, kind)`` of a "real" object (``kinds``: ``KINDS_BY_VARIETY[variety]``);
    ``kind`` is ``"base"`` for the base object ``base_builder(rng)``. Draws from
    ``variant_rng`` only, plus ``rng`` where the base object is built."""
    if variant_rng.random() < P_BASE:
        parts, support = base_builder(rng)
        return parts, support, "base"
    kind = choice(variant_rng, kinds[label])
    if kind == "regranulate":
        parts, support = base_builder(rng)
        merges = splits = 0
        while merges + splits == 0:
            merges = int(variant_rng.integers(0, 3))
            splits = int(variant_rng.integers(0, 3))
    else:
        parts, support = _VARIANTS[kind](variant_rng)
        merges = int(variant_rng.random() < P_MERGE)
        splits = int(variant_rng.random() < P_SPLIT)
    min_parts = 2
    parts = regranulate(variant_rng, parts, merges=merges, splits=splits, min_parts=min_parts)
    return parts, support, kind


# --------------------------------------------------------------------------- chairs


def _split_back_chair(rng):
    return chairs.chair(rng, split_back=True)


def _posts_to_floor_chair(rng):
    """Front legs ``leg_0, leg_1``; rear legs that continue up as the back posts
    ``back_post_0, back_post_1`` (one bent bar each side); a ``back_rail`` on top and a
    ``back`` panel or ``back_slat_*`` between the posts."""
    hx, hy = rng.uniform(0.17, 0.32), rng.uniform(0.16, 0.3)
    rc = rng.uniform(0.05, 0.3) * min(hx, hy) if rng.random() < 0.4 else 0.0
    fp = Footprint("rrect", hx, hy, rc)
    ts = rng.uniform(0.025, 0.08)
    seat_top = rng.uniform(0.35, 0.6)
    seat_bottom = seat_top - ts
    parts = [("seat", slab(fp.outline, seat_bottom, seat_top))]
    half = rng.uniform(0.012, 0.03)
    sides = int(choice(rng, (4, 12)))
    radius = half * (np.sqrt(2) if sides == 4 else 1.0)
    inset = radius + rc * 0.3 + rng.uniform(0.005, 0.04)
    x, y = hx - inset, hy - inset
    z_leg_top = seat_bottom + ts / 2
    obstacles = []
    for i, sx in enumerate((1, -1)):
        bottom, top = (sx * x, y, 0.0), (sx * x, y, z_leg_top)
        parts.append((f"leg_{i}", strut(bottom, top, half, half, sides=sides)))
        obstacles.append((sample_segment(bottom, top), radius))
    hb = rng.uniform(0.25, 0.6)
    tilt = rng.uniform(0, np.radians(18)) if rng.random() < 0.7 else 0.0
    kick = rng.uniform(0, 0.06) if rng.random() < 0.5 else 0.0  # feet further back
    z_top = seat_top + hb
    rh = rng.uniform(0.03, min(0.12, 0.35 * hb))
    knee = np.array([0.0, -y, seat_top])
    up = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    for i, sx in enumerate((1, -1)):
        path = np.array(
            [
                [sx * x, -y - kick, 0.0],
                [sx * x, -y, seat_bottom],
                [sx * x, -y, seat_top],
                [sx * x, *(knee[1:] + up[1:] * (hb - 0.5 * rh))],
            ]
        )
        parts.append((f"back_post_{i}", _bent_bar(path, half, sides)))
        obstacles.append((sample_segment(path[0], path[1]), radius))
    # Back pieces are built upright about the knee line and tilted with the posts.
    rail_t = half * rng.uniform(1.2, 1.8)
    hang = x + radius + rng.uniform(0.002, 0.03)
    back_parts = [
        ("back_rail", box((-hang, -y - rail_t / 2, z_top - rh), (hang, -y + rail_t / 2, z_top)))
    ]
    inner = x - 0.5 * radius
    if rng.random() < 0.5:
        pt = half * rng.uniform(0.5, 0.9)
        z_lo = seat_top - ts / 2
        back_parts.append(
            ("back", box((-inner, -y - pt, z_lo), (inner, -y + pt, z_top - 0.5 * rh)))
        )
    else:
        k = int(rng.integers(2, 6))
        gap = 2 * (x - radius)
        sw = min(rng.uniform(0.008, 0.04), 0.8 * gap / (k + 1))
        st = half * rng.uniform(0.4, 0.8)
        for j, sx in enumerate((np.arange(k) + 1) / (k + 1) * gap - gap / 2):
            lo = (sx - sw / 2, -y - st, seat_top - 0.3 * ts)
            back_parts.append((f"back_slat_{j}", box(lo, (sx + sw / 2, -y + st, z_top - rh / 2))))
    for _, mesh in back_parts:
        rotate_about(mesh, tilt, (1.0, 0, 0), knee)
    parts += back_parts
    return parts, Support(fp, z_leg_top, half, 1.0, sides, obstacles)


def _bent_bar(path: np.ndarray, half: float, sides: int) -> trimesh.Trimesh:
    """A bar of half-width ``half`` along the planar polyline ``path [K, 3]`` (a straight
    strut when the path is straight)."""
    seg = np.diff(path, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    if max(np.linalg.norm(np.cross(seg[0], s)) for s in seg) < 1e-6:
        return strut(path[0], path[-1], half, half, sides=sides)
    keep = np.concatenate([[True], np.linalg.norm(np.cross(seg[:-1], seg[1:]), axis=1) > 1e-9])
    return sweep(np.concatenate([path[:-1][keep], path[-1:]]), half, half, sides)


def _office_chair(rng):
    """A seat on a central ``column`` and a 5-star ``base`` (or both as one ``base``), a back
    (one part or its pieces) and maybe arms."""
    seat, seat_mesh = chairs._seat(rng)
    fp = seat.footprint
    parts = [("seat", seat_mesh)]
    rcol = rng.uniform(0.018, 0.04)
    rb = rng.uniform(0.85, 1.25) * max(fp.hx, fp.hy)
    bt = rng.uniform(0.02, 0.05)
    fw = rng.uniform(0.03, 0.06)
    rot = rng.uniform(0, 2 * np.pi)
    star = loft(np.stack([tables._star(5, rb, fw, rot, z) for z in (0.0, bt)]))
    z_leg_top = seat.bottom + seat.thickness / 2
    col_sides = int(choice(rng, (12, 16, 24)))
    column = strut(
        (0, 0, bt / 2), (0, 0, z_leg_top), rcol * rng.uniform(1.0, 1.5), rcol, sides=col_sides
    )
    if rng.random() < 0.3:
        parts.append(("base", union([star, column])))
    else:
        parts += [("column", column), ("base", star)]
    sides = int(choice(rng, (4, 12)))
    parts += chairs._back_and_arms(rng, seat, sides, split_back=rng.random() < 0.5)
    obstacles = [(sample_segment((0, 0, 0), (0, 0, z_leg_top)), 1.5 * rcol)]
    for i in range(5):
        a = rot + 2 * np.pi * i / 5
        tip = (rb * np.cos(a), rb * np.sin(a), bt / 2)
        obstacles.append((sample_segment((0, 0, bt / 2), tip), fw * 0.75))
    support = Support(fp, z_leg_top, rng.uniform(0.01, 0.02), 1.0, 12, obstacles, rb)
    return parts, support


_STOOL_LEGS = LegRanges(
    half=(0.011, 0.03), taper=(0.5, 1.0), splay_p=0.6, splay_deg=(3, 12), inset=0.2
)


_SQUAT_STOOL_LEGS = LegRanges(
    half=(0.025, 0.055), taper=(0.5, 1.0), splay_p=0.8, splay_deg=(6, 20), inset=0.35
)


def _stool(rng, *, half_size=(0.13, 0.22), height=(0.4, 0.85), legs=_STOOL_LEGS):
    """No back: a round or square seat on 3-4 legs, maybe a ``foot_ring`` or stretchers.
    ``half_size``, ``height``: the ranges of the seat's half-size and top height."""
    if rng.random() < 0.55:
        r = rng.uniform(*half_size)
        fp = Footprint("ellipse", r, r)
    else:
        h = rng.uniform(*half_size)
        fp = Footprint("rrect", h, h, rng.uniform(0.0, 0.4) * h)
    ts = rng.uniform(0.025, 0.08)
    seat_top = rng.uniform(*height)
    seat_bottom = seat_top - ts
    bevel = rng.uniform(0, 0.4) * ts if rng.random() < 0.4 else 0.0
    parts = [("seat", slab(fp.outline, seat_bottom, seat_top, bevel))]
    n_legs = int(choice(rng, (3, 4), p=(0.45, 0.55)))
    z_leg_top = seat_bottom + ts / 2
    legs = draw_legs(rng, fp, n_legs, z_leg_top, ts, legs)
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs.meshes)]
    obstacles = list(legs.obstacles)
    ring = rng.random()
    if ring < 0.45:
        z = rng.uniform(0.2, 0.45) * z_leg_top
        pts = on_legs(legs.bottoms, legs.tops, z)
        rs = rng.uniform(0.4, 0.7) * legs.half * legs.taper
        pieces = []
        for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
            d = (b - a) / np.linalg.norm(b - a)
            pieces.append(strut(a - d * rs, b + d * rs, rs, rs, sides=12, ref=(0, 0, 1.0)))
            obstacles.append((sample_segment(a, b), rs))
        parts.append(("foot_ring", union(pieces)))
    elif ring < 0.7:
        stretchers, stretcher_obstacles = chairs._stretchers(rng, legs, z_leg_top)
        parts += stretchers
        obstacles += stretcher_obstacles
    return parts, Support(fp, z_leg_top, legs.half, legs.taper, legs.sides, obstacles)


def _squat_stool(rng):
    """A low stool (``"real2"``): a seat about as wide as the stool is high (half-size
    0.16-0.26 at a height of 0.35-0.6) on thick legs that mostly splay out."""
    return _stool(rng, half_size=(0.16, 0.26), height=(0.35, 0.6), legs=_SQUAT_STOOL_LEGS)


def _seat_rail_chair(rng):
    """Four legs joined 0-0.1 under the seat by ``rail_*`` (``"real3"``): all round
    (probability 0.5), the two sides (0.3) or front and back (0.2); a back (one part or its
    pieces), maybe arms and low stretchers."""
    seat, seat_mesh = chairs._seat(rng)
    parts = [("seat", seat_mesh)]
    z_leg_top = seat.bottom + seat.thickness / 2
    legs = draw_legs(rng, seat.footprint, 4, z_leg_top, seat.thickness, chairs.LEG_RANGES)
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs.meshes)]
    parts += chairs._back_and_arms(rng, seat, legs.sides, split_back=rng.random() < 0.5)
    obstacles = list(legs.obstacles)
    rh = rng.uniform(0.012, 0.05)  # rail half-height
    z_mid = seat.bottom - rng.uniform(0.0, 0.1) - rh + 0.3 * rh  # the top just in the seat
    z_mid = max(z_mid, 0.55 * z_leg_top)
    r_leg = legs.half * (legs.taper + (1 - legs.taper) * z_mid / z_leg_top)
    rt = rng.uniform(0.3, 0.8) * r_leg
    pts = on_legs(legs.bottoms, legs.tops, z_mid)  # by angle from -x-y: back, side, front, side
    pairs = [(0, 1), (1, 2), (2, 3), (3, 0)]
    pick = rng.random()
    if pick >= 0.5:
        pairs = pairs[1::2] if pick < 0.8 else pairs[0::2]  # sides (along y), else front/back
    for i, (a, b) in enumerate(pairs):
        rail = strut(pts[a], pts[b], rh, rh, sides=4, ref=(0, 0, 1.0), aspect=rt / rh)
        parts.append((f"rail_{i}", rail))
        obstacles.append((sample_segment(pts[a], pts[b]), rt))
    if rng.random() < 0.3:
        stretchers, stretcher_obstacles = chairs._stretchers(rng, legs, z_leg_top)
        parts += stretchers
        obstacles += stretcher_obstacles
    support = Support(seat.footprint, z_leg_top, legs.half, legs.taper, legs.sides, obstacles)
    return parts, support


def _club_chair(rng):
    """An upholstered armchair (``"real3"``): a ``shell`` (both arms and the back frame, one
    piece), a ``seat_cushion`` between the arms, a ``back_cushion`` leaning on the back frame
    (maybe above it), on a ``base`` on four short ``leg_*``. The back is at -y."""
    hx, hy = rng.uniform(0.32, 0.5), rng.uniform(0.3, 0.45)
    feet = rng.uniform(0.04, 0.2)
    z_base = feet + rng.uniform(0.06, 0.15)
    aw, bt = rng.uniform(0.05, 0.16), rng.uniform(0.06, 0.16)  # arm width, back thickness
    z_arm = z_base + rng.uniform(0.18, 0.45)
    z_back = z_arm + rng.uniform(0.05, 0.35)
    z_shell = z_base - rng.uniform(0.02, 1.0) * (z_base - feet)
    ov = 0.01  # overlap between touching pieces
    shell = union(
        [
            box((-hx, -hy, z_shell), (-hx + aw, hy, z_arm)),
            box((hx - aw, -hy, z_shell), (hx, hy, z_arm)),
            box((-hx + aw - ov, -hy, z_shell), (hx - aw + ov, -hy + bt, z_back)),
        ]
    )
    inset = rng.uniform(0.0, 0.03)
    parts = [("base", box((-hx + inset, -hy + inset, feet), (hx - inset, hy - inset, z_base)))]
    parts.append(("shell", shell))
    ct = rng.uniform(0.06, 0.16)
    xi = hx - aw + ov
    front = hy - rng.uniform(0.0, 0.04)
    parts.append(("seat_cushion", box((-xi, -hy + bt - ov, z_base - ov), (xi, front, z_base + ct))))
    bc = rng.uniform(0.06, 0.18)
    z_bc = z_back + rng.uniform(-0.08, 0.1)
    y0 = -hy + bt - ov
    cushion = box((-xi + ov, y0, z_base + ct - ov), (xi - ov, y0 + bc, z_bc))
    rotate_about(cushion, rng.uniform(0.0, np.radians(12)), (1.0, 0, 0), (0, y0, z_base + ct))
    parts.append(("back_cushion", cushion))
    half = rng.uniform(0.015, 0.04)
    sides = int(choice(rng, (4, 12)))
    obstacles = []
    fi = half * 1.5 + rng.uniform(0.0, 0.06)
    for i, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        bottom, top = (
            (sx * (hx - fi), sy * (hy - fi), 0.0),
            (sx * (hx - fi), sy * (hy - fi), feet + ov),
        )
        parts.append((f"leg_{i}", strut(bottom, top, half, half, sides=sides)))
        obstacles.append((sample_segment(bottom, top), half * np.sqrt(2)))
    fp = Footprint("rrect", hx - inset, hy - inset, 0.0)
    return parts, Support(fp, feet + ov, half, 1.0, sides, obstacles)


# --------------------------------------------------------------------------- tables


def _legged_table(rng, top: tables._Top, top_mesh, *, stretchers: bool):
    """``top_mesh`` on 3-4 legs, maybe aprons, and stretchers when asked (else maybe a shelf)."""
    fp = top.footprint
    parts = [("top", top_mesh)]
    n_legs = 4 if fp.kind == "rrect" and rng.random() < 0.85 else int(choice(rng, (3, 4)))
    legs = draw_legs(rng, fp, n_legs, top.z_attach, top.thickness, tables.LEG_RANGES)
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs.meshes)]
    obstacles = list(legs.obstacles)
    if rng.random() < 0.5:
        aprons, apron_obstacles = tables._aprons(rng, top, legs)
        parts += aprons
        obstacles += apron_obstacles
    if stretchers:
        found, stretcher_obstacles = chairs._stretchers(rng, legs, top.z_attach)
        parts += found
        obstacles += stretcher_obstacles
    elif rng.random() < 0.3:
        parts.append(("shelf", tables._shelf(rng, top, legs)))
    return parts, Support(fp, top.z_attach, legs.half, legs.taper, legs.sides, obstacles)


def _stretcher_table(rng):
    top, top_mesh = tables._top(rng)
    return _legged_table(rng, top, top_mesh, stretchers=True)


def _round_table(rng):
    """A round or oval top on legs (or, with probability 0.3, on a pedestal)."""
    r = rng.uniform(0.25, 0.6)
    fp = Footprint("ellipse", r, r * (1.0 if rng.random() < 0.5 else rng.uniform(0.5, 0.9)))
    tt = rng.uniform(0.015, 0.07)
    height = rng.uniform(0.4, 1.0)
    bottom = height - tt
    top = tables._Top(fp, tt, bottom, bottom + tt / 2)
    top_mesh = slab(lambda inset: fp.outline(inset, n=64), bottom, height)
    if rng.random() < 0.3:
        pedestal_parts, support = tables._pedestal(rng, top)
        return [("top", top_mesh)] + pedestal_parts, support
    return _legged_table(rng, top, top_mesh, stretchers=rng.random() < 0.3)


def _boards_table(rng):
    """A legged table whose top is 2-5 boards ``top.0, top.1, ...`` across y, neighbours
    overlapping a little, alternate boards a hair higher (no shared face planes)."""
    top, top_mesh = tables._top(rng)
    parts, support = _legged_table(rng, top, top_mesh, stretchers=rng.random() < 0.3)
    fp = top.footprint
    k = int(rng.integers(2, 6))
    edges = np.linspace(-fp.hy, fp.hy, k + 1)
    edges[1:-1] += rng.uniform(-0.2, 0.2, k - 1) * (2 * fp.hy / k)
    overlap = 0.01 * fp.hy
    outline_xy = fp.outline(0.0, n=64)
    z0, z1 = top.bottom, top.bottom + top.thickness
    boards = []
    for i in range(k):
        poly = _clip_y(
            outline_xy, edges[i] - overlap * (i > 0), edges[i + 1] + overlap * (i < k - 1)
        )
        dz = 1e-3 * top.thickness * (i % 2)
        rings = [np.concatenate([poly, np.full((len(poly), 1), z)], 1) for z in (z0 + dz, z1 + dz)]
        boards.append((f"top.{i}", loft(np.stack(rings))))
    return boards + parts[1:], support


def _floor_plate_table(rng):
    """A legged table standing on a thin ``floor_plate`` (``"real2"``): a slab of the top's
    outline (scaled to 0.9-1.1, grown until every foot is on it), 0.002-0.03 thick, from the
    lowest foot up: the legs stand in it."""
    top, top_mesh = tables._top(rng)
    parts, support = _legged_table(rng, top, top_mesh, stretchers=rng.random() < 0.2)
    fp = top.footprint
    legs = [m for n, m in parts if n.startswith("leg_")]
    z0 = min(float(m.bounds[0, 2]) for m in legs)  # a splayed foot's corner dips below 0
    feet = np.concatenate([m.vertices[m.vertices[:, 2] < 0.02 * top.z_attach, :2] for m in legs])
    s = rng.uniform(0.9, 1.1)
    while not np.all(Footprint(fp.kind, s * fp.hx, s * fp.hy, s * fp.rc).contains(feet, 0.005)):
        s *= 1.05
    plate = Footprint(fp.kind, s * fp.hx, s * fp.hy, s * fp.rc)
    t = rng.uniform(0.002, 0.03)
    parts.append(("floor_plate", slab(lambda inset: plate.outline(inset, n=64), z0, z0 + t)))
    return parts, support


def _clip_y(poly: np.ndarray, y_lo: float, y_hi: float) -> np.ndarray:
    """The convex polygon ``poly [S, 2]`` (counter-clockwise) clipped to ``y_lo <= y <= y_hi``."""
    for sign, bound in ((1.0, y_lo), (-1.0, y_hi)):
        out = []
        for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            da, db = sign * (a[1] - bound), sign * (b[1] - bound)
            if da >= 0:
                out.append(a)
            if da * db < 0:
                out.append(a + (b - a) * da / (da - db))
        poly = np.array(out)
    keep = np.linalg.norm(poly - np.roll(poly, -1, axis=0), axis=1) > 1e-9
    return poly[keep]


_VARIANTS = {
    "split_back": _split_back_chair,
    "posts_to_floor": _posts_to_floor_chair,
    "office": _office_chair,
    "stool": _stool,
    "squat_stool": _squat_stool,
    "seat_rails": _seat_rail_chair,
    "club": _club_chair,
    "stretchers": _stretcher_table,
    "boards": _boards_table,
    "round": _round_table,
    "floor_plate": _floor_plate_table,
    "real_mug": mugs.real_mug,
}


# --------------------------------------------------------------------------- merges, splits


def regranulate(rng, parts: list, *, merges: int, splits: int, min_parts: int = 2) -> list:
    """``parts`` with up to ``merges`` merges of two touching parts (``a+b``, at a's place)
    and up to ``splits`` splits of a long part into two overlapping pieces (``name.0``,
    ``name.1``). A merge or split whose result is not a clean single solid is skipped; merges
    stop at ``min_parts`` parts."""
    parts = list(parts)
    for _ in range(merges):
        if len(parts) <= min_parts:
            break
        parts = _merge_one(rng, parts)
    for _ in range(splits):
        parts = _split_one(rng, parts)
    return parts


def _touching(a: trimesh.Trimesh, b: trimesh.Trimesh) -> bool:
    lo, hi = np.maximum(a.bounds[0], b.bounds[0]), np.minimum(a.bounds[1], b.bounds[1])
    if np.any(lo >= hi):
        return False
    inter = trimesh.boolean.intersection([a, b], engine="manifold")
    return not inter.is_empty and inter.volume > 1e-9 * min(a.volume, b.volume)


def _merge_one(rng, parts: list) -> list:
    order = rng.permutation(len(parts))
    for i in order:
        for j in rng.permutation(len(parts)):
            if i == j or not _touching(parts[i][1], parts[j][1]):
                continue
            a, b = sorted((int(i), int(j)))
            merged = union([parts[a][1], parts[b][1]])
            if mesh_problems(merged) or solid_bodies(merged) != 1:
                continue
            name = f"{parts[a][0]}+{parts[b][0]}"
            return [*parts[:a], (name, merged), *parts[a + 1 : b], *parts[b + 1 :]]
    return parts


def _split_one(rng, parts: list) -> list:
    candidates = [i for i, (n, _) in enumerate(parts) if _SPLITTABLE.fullmatch(n)]
    for i in rng.permutation(candidates) if candidates else ():
        name, mesh = parts[int(i)]
        pieces = split_part(rng, mesh)
        if pieces is not None:
            named = [(f"{name}.{k}", p) for k, p in enumerate(pieces)]
            return [*parts[: int(i)], *named, *parts[int(i) + 1 :]]
    return parts


def split_part(rng, mesh: trimesh.Trimesh):
    """Two overlapping pieces of ``mesh``, cut across its longest bounding-box axis at 35-65%
    of it (overlap 4% of that extent), or None when a piece is not one clean solid."""
    lo, hi = mesh.bounds
    axis = int(np.argmax(hi - lo))
    extent = hi[axis] - lo[axis]
    cut = lo[axis] + rng.uniform(0.35, 0.65) * extent
    pad = 0.02 * extent
    pieces = []
    for side in (0, 1):
        box_lo, box_hi = lo - 1.0 * extent, hi + 1.0 * extent
        if side == 0:
            box_hi[axis] = cut + pad
        else:
            box_lo[axis] = cut - pad
        piece = trimesh.boolean.intersection([mesh, box(box_lo, box_hi)], engine="manifold")
        if piece.is_empty or mesh_problems(piece) or solid_bodies(piece) != 1:
            return None
        if piece.body_count != 1:
            return None
        pieces.append(piece)
    return pieces
