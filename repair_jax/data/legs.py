"""Legs under a seat or a table top, shared by the chair and table generators: the footprint
legs may stand in, the leg layout, the legs' random draws, and the redundant (OOD) extra legs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from repair_jax.data.primitives import choice, clearance, outline, sample_segment, strut


@dataclasses.dataclass(frozen=True)
class Footprint:
    """The outline under a seat or table top: ``kind`` ``"rrect"`` (half-sizes ``hx, hy``,
    corner radius ``rc``) or ``"ellipse"`` (semi-axes ``hx, hy``), centred on the origin."""

    kind: str  # "rrect" | "ellipse"
    hx: float
    hy: float
    rc: float = 0.0

    def outline(self, inset: float = 0.0, n: int = 48) -> np.ndarray:
        if self.kind == "ellipse":
            return outline("ellipse", self.hx - inset, self.hy - inset, n=n)
        rc = max(self.rc - inset, 0.3 * self.rc) if self.rc > 0 else 0.0
        return outline("rrect", self.hx - inset, self.hy - inset, rc, n=n)

    def contains(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """``xy: [..., 2]`` -> ``[...]`` bool: at least ``margin`` inside the outline."""
        xy = np.asarray(xy, float)
        if self.kind == "ellipse":
            r = np.sqrt((xy[..., 0] / self.hx) ** 2 + (xy[..., 1] / self.hy) ** 2)
            return (1 - r) * min(self.hx, self.hy) >= margin
        q = np.abs(xy) - (np.array([self.hx, self.hy]) - self.rc)
        dist = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0) - self.rc
        return dist <= -margin


def leg_layout(rng, fp: Footprint, n: int, inset: float, margin: float) -> np.ndarray:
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
class Support:
    """What the OOD step needs to paste extra legs under a seat or top."""

    footprint: Footprint
    z_attach: float  # leg tops end here (inside the seat/top)
    leg_half: float  # half-width of a leg at its top
    leg_taper: float
    sides: int
    obstacles: list  # (polyline [K, 3], radius) of legs, stretchers, aprons, columns
    keep_out_radius: float = 0.0  # around the origin (a pedestal base), preferred to avoid


def extra_legs(rng, support: Support, count: int, z_floor: float, start: int):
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
            poly = sample_segment(bottom, top)
            if clearance(poly, radius, obstacles) < 0.004:
                continue
            placed = (bottom, top, radius)
            break
        if placed is None:
            raise RuntimeError("could not place a redundant leg (should not happen)")
        bottom, top, radius = placed
        mesh = strut(
            bottom, top, half * support.leg_taper, half, sides=support.sides, ref=(1.0, 0, 0)
        )
        parts.append((f"leg_{start + j}", mesh))
        obstacles.append((sample_segment(bottom, top), radius))
    return parts


def leg_struts(positions: np.ndarray, z_top: float, *, half, taper, splay, sides, fp_kind):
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
        meshes.append(strut(b, t, half * taper, half, sides=sides, ref=ref))
    return meshes, (bottoms, tops)


def on_legs(bottoms, tops, z):
    """Leg axis points ``[n, 3]`` at height z (legs run from bottoms to tops)."""
    f = (z - bottoms[:, 2]) / (tops[:, 2] - bottoms[:, 2])
    return bottoms + (tops - bottoms) * f[:, None]


@dataclasses.dataclass(frozen=True)
class LegRanges:
    """The ranges a class draws its legs from (chairs and tables differ only in these).

    Attributes:
      half: (low, high) of a leg's half-width at its top.
      taper: (low, high) of the foot-to-top width ratio, drawn with probability 0.4, else 1.
      splay_p: probability that the legs splay outward.
      splay_deg: (low, high) of the splay angle in degrees (capped so feet stay under the slab).
      inset: largest inset of the layout, as a fraction of the footprint's smaller half-size.
    """

    half: tuple[float, float]
    taper: tuple[float, float]
    splay_p: float
    splay_deg: tuple[float, float]
    inset: float


@dataclasses.dataclass
class LegSet:
    """Drawn legs. ``bottoms, tops: [n, 3]`` leg axis end points; ``half``: half-width at the
    top; ``taper``: foot/top width ratio; ``radius``: bounding radius of a leg's cross-section;
    ``obstacles``: one (polyline [24, 3], radius) per leg, for placing other parts clear of it."""

    meshes: list
    bottoms: np.ndarray
    tops: np.ndarray
    half: float
    taper: float
    sides: int
    radius: float
    obstacles: list


def draw_legs(rng, fp: Footprint, n_legs: int, z_top: float, thickness: float, ranges: LegRanges):
    """``n_legs`` legs from the floor into a slab of ``thickness`` whose legs end at ``z_top``.

    RNG draws, in order: cross-section sides, half-width, taper (coin, value), splay (coin,
    value), inset, then ``leg_layout``'s own draws.
    """
    sides = int(choice(rng, (4, 6, 8, 12, 16, 24), p=(0.4, 0.05, 0.1, 0.15, 0.15, 0.15)))
    half = rng.uniform(*ranges.half)
    taper = rng.uniform(*ranges.taper) if rng.random() < 0.4 else 1.0
    radius = half * (np.sqrt(2) if sides == 4 else 1.0)
    splay = 0.0
    if rng.random() < ranges.splay_p:
        max_splay = np.arcsin(min(1.0, 0.35 * thickness / radius))
        low, high = ranges.splay_deg
        splay = min(rng.uniform(np.radians(low), np.radians(high)), max_splay)
    inset = rng.uniform(0.0, ranges.inset) * min(fp.hx, fp.hy)
    margin = radius + 0.004 + thickness / 2 * np.tan(splay)
    pos = leg_layout(rng, fp, n_legs, inset, margin)
    meshes, (bottoms, tops) = leg_struts(
        pos, z_top, half=half, taper=taper, splay=splay, sides=sides, fp_kind=fp.kind
    )
    obstacles = [(sample_segment(b, t), radius) for b, t in zip(bottoms, tops, strict=True)]
    return LegSet(meshes, bottoms, tops, half, taper, sides, radius, obstacles)
