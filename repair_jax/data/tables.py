"""Procedural tables: a top on legs (with optional aprons and a shelf) or on a pedestal.

Part names: ``top, leg_*, apron_*, shelf`` or ``top, pedestal, base``. The OOD variant adds
redundant legs under the top (``legs.extra_legs``), clear of the pedestal's base when it can.
The "real" variety's tables (stretchers, tops of several boards ``top.*``, round tops on legs)
are built from these helpers in :mod:`repair_jax.data.variety`.

Each helper draws from the one ``rng`` in the order the original single function did, so a
seed gives the same table bit for bit; the order is part of the generator's contract.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from repair_jax.data.legs import Footprint, LegRanges, LegSet, Support, draw_legs, on_legs
from repair_jax.data.primitives import choice, loft, sample_segment, slab, strut

LEG_RANGES = LegRanges(
    half=(0.012, 0.05), taper=(0.4, 1.0), splay_p=0.3, splay_deg=(2, 12), inset=0.3
)


@dataclasses.dataclass(frozen=True)
class _Top:
    """The table top: its footprint, thickness, bottom height and where legs end (z_attach)."""

    footprint: Footprint
    thickness: float
    bottom: float
    z_attach: float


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


def table(rng) -> tuple[list, Support]:
    """One table from ``rng``: ``(parts [(name, mesh)], support for the OOD extra legs)``."""
    top, top_mesh = _top(rng)
    parts = [("top", top_mesh)]
    p_pedestal = 0.5 if top.footprint.kind == "ellipse" else 0.15
    if rng.random() < p_pedestal:
        pedestal_parts, support = _pedestal(rng, top)
        return parts + pedestal_parts, support
    fp = top.footprint
    n_legs = 4 if fp.kind == "rrect" and rng.random() < 0.85 else int(choice(rng, (3, 4)))
    legs = draw_legs(rng, fp, n_legs, top.z_attach, top.thickness, LEG_RANGES)
    parts += [(f"leg_{i}", m) for i, m in enumerate(legs.meshes)]
    obstacles = legs.obstacles
    if rng.random() < 0.5:  # aprons: boards under the top between neighbouring legs
        aprons, apron_obstacles = _aprons(rng, top, legs)
        parts += aprons
        obstacles += apron_obstacles
    if rng.random() < 0.3:  # lower shelf through the legs
        parts.append(("shelf", _shelf(rng, top, legs)))
    support = Support(fp, top.z_attach, legs.half, legs.taper, legs.sides, obstacles)
    return parts, support


def _top(rng) -> tuple[_Top, trimesh.Trimesh]:
    """Footprint (box, rounded or round/oval), thickness, height and bevel of the top."""
    top_kind = choice(rng, ("box", "rounded", "round"), p=(0.45, 0.2, 0.35))
    if top_kind == "round":
        r = rng.uniform(0.25, 0.65)
        fp = Footprint("ellipse", r, r * (1.0 if rng.random() < 0.6 else rng.uniform(0.55, 1.0)))
    else:
        hx = rng.uniform(0.25, 1.0)
        hy = rng.uniform(0.2, 0.6)
        rc = rng.uniform(0.05, 0.5) * min(hx, hy) if top_kind == "rounded" else 0.0
        fp = Footprint("rrect", hx, hy, rc)
    tt = rng.uniform(0.015, 0.08)
    height = rng.uniform(0.35, 1.1)
    bottom = height - tt
    bevel = rng.uniform(0, 0.5) * tt if rng.random() < 0.3 else 0.0
    top = _Top(fp, tt, bottom, bottom + tt / 2)
    return top, slab(fp.outline, bottom, height, bevel)


def _pedestal(rng, top: _Top) -> tuple[list, Support]:
    """A central column on a disc or radial-feet base: ``(parts, support)``; redundant legs
    prefer to stand outside the base (``keep_out_radius``)."""
    fp, z_attach = top.footprint, top.z_attach
    rcol = rng.uniform(0.025, 0.11)
    rcol = min(rcol, 0.35 * min(fp.hx, fp.hy))
    # Base radius from the top's mean size (a long narrow top still gets a stable base).
    rb = min(rng.uniform(0.45, 0.9) * np.sqrt(fp.hx * fp.hy), 0.95 * max(fp.hx, fp.hy))
    bt = rng.uniform(0.015, 0.06)
    sides = int(choice(rng, (4, 8, 12, 16, 24, 32)))
    base = _pedestal_base(rng, rb, bt, rcol, sides)
    col_taper = rng.uniform(0.6, 1.6) if rng.random() < 0.5 else 1.0
    col_taper = min(col_taper, 0.9 * rb / rcol)  # the column's foot stays on the base
    column = strut((0, 0, bt / 2), (0, 0, z_attach), rcol * col_taper, rcol, sides=sides)
    col_radius = rcol * max(col_taper, 1.0) * (np.sqrt(2) if sides == 4 else 1.0)
    obstacles = [(sample_segment((0, 0, 0), (0, 0, z_attach)), col_radius)]
    leg_half = rng.uniform(0.012, 0.035)
    leg_sides = int(choice(rng, (4, 12)))
    support = Support(fp, z_attach, leg_half, 1.0, leg_sides, obstacles, keep_out_radius=rb)
    return [("pedestal", column), ("base", base)], support


def _pedestal_base(rng, rb: float, bt: float, rcol: float, sides: int) -> trimesh.Trimesh:
    """A disc of radius ``rb`` and thickness ``bt`` (domed with probability 0.5) or radial feet."""
    if rng.random() < 0.5:  # disc base, possibly domed
        base_fp = Footprint("ellipse", rb, rb)
        dome = rng.uniform(0, 0.6) * bt if rng.random() < 0.5 else 0.0
        return slab(
            lambda inset: base_fp.outline(inset, n=max(sides, 16)),
            0.0,
            bt,
            min(dome, 0.6 * (rb - rcol)),
        )
    k = int(rng.integers(3, 6))  # radial feet
    fw = min(rng.uniform(0.015, 0.05), 0.6 * rb * np.sin(np.pi / k))
    rot = rng.uniform(0, 2 * np.pi)
    return loft(np.stack([_star(k, rb, fw, rot, z) for z in (0, bt)]))


def _aprons(rng, top: _Top, legs: LegSet) -> tuple[list, list]:
    """Boards under the top between neighbouring legs: ``(parts, obstacles)``."""
    bottom, tt, z_attach = top.bottom, top.thickness, top.z_attach
    n_legs = len(legs.meshes)
    ah = rng.uniform(0.03, 0.15) * min(1.0, bottom / 0.4)
    r_leg = legs.half * (legs.taper + (1 - legs.taper) * (bottom - ah) / z_attach)
    at = rng.uniform(0.25, 0.6) * r_leg
    z_mid = bottom - ah / 2 + tt * 0.2
    pts = on_legs(legs.bottoms, legs.tops, z_mid)
    parts, obstacles = [], []
    for i in range(n_legs):
        a, b = pts[i], pts[(i + 1) % n_legs]
        apron = strut(
            a,
            b,
            ah / 2 + tt * 0.2,
            ah / 2 + tt * 0.2,
            sides=4,
            ref=(0, 0, 1.0),
            aspect=at / (ah / 2 + tt * 0.2),
        )
        parts.append((f"apron_{i}", apron))
        obstacles.append((sample_segment(a, b), at))
    return parts, obstacles


def _shelf(rng, top: _Top, legs: LegSet) -> trimesh.Trimesh:
    """A lower shelf through the legs, its corners pushed out by up to a leg radius."""
    z_sh = rng.uniform(0.08, 0.35) * top.bottom
    sh = rng.uniform(0.012, 0.04)
    pts = on_legs(legs.bottoms, legs.tops, z_sh)[:, :2]
    grow = 1.0 + rng.uniform(0.0, 1.0) * legs.radius / np.linalg.norm(pts, axis=1, keepdims=True)
    poly = pts * grow
    rings = [
        np.concatenate([poly, np.full((len(poly), 1), z)], 1)
        for z in (z_sh - sh / 2, z_sh + sh / 2)
    ]
    return loft(np.stack(rings))
