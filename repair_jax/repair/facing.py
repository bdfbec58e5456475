"""Facing from geometry: the yaws that align an object's minimum-area bounding rectangle.

The yaw hypotheses of :func:`repair_jax.repair.frame.predict_any_frame` are ``2 pi / K`` apart,
so the chosen one is off the object's facing by up to ``pi / K`` (11.25 degrees for 16), and
the models place parts less precisely the further off they are. Objects made by people are
mostly rectangular in plan (a seat, a table top, legs at its corners): the minimum-area
rectangle of the parts a repair leaves in place gives the facing up to a quarter turn, and
exactly. :func:`snapped_yaws` turns that into candidate yaws for the model.
"""

from __future__ import annotations

import numpy as np

from repair_jax.repair.choices import checked_name, resolve_recorded

#: How many yaws :func:`snapped_yaws` gives.
SNAPPED_YAWS = 5
#: ``snapped_yaws`` needs this many points in the cloud it aligns to; with fewer it uses the
#: whole observed cloud.
MIN_POINTS = 3


def convex_hull_2d(points) -> np.ndarray:
    """``[H, 2]`` the convex hull of ``points: [M, 2]`` counter-clockwise (Andrew's monotone
    chain; collinear points dropped). Fewer than 3 distinct points come back as they are."""
    p = np.unique(np.asarray(points, np.float64).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(p) < 3:
        return p
    return _monotone_chain(p[~_inside_support_polygon(p)])  # still sorted; every hull vertex kept


def _monotone_chain(p: np.ndarray) -> np.ndarray:
    """``[H, 2]`` Andrew's monotone chain over ``p: [M, 2]``, distinct points sorted by x, then y
    (``np.unique``'s order), at least 3 of them: the hull counter-clockwise, collinear points
    dropped. :func:`convex_hull_2d` runs it on the points its prefilter keeps."""

    def half(seq):
        out: list = []
        for x in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (x[1] - ay) - (by - ay) * (x[0] - ax) > 0:
                    break
                out.pop()
            out.append(x)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.asarray(lower[:-1] + upper[:-1])


def _inside_support_polygon(p: np.ndarray, directions: int = 32) -> np.ndarray:
    """``[M] bool``: the points strictly inside the convex polygon of ``p``'s extreme points in
    ``directions`` directions (Akl-Toussaint). They cannot be hull vertices, and dropping them
    (most of a dense cloud) leaves the hull's Python loop a few points."""
    angles = 2 * np.pi * np.arange(directions) / directions
    support = np.argmax(p @ np.stack([np.cos(angles), np.sin(angles)]), axis=0)
    # Counter-clockwise as the direction turns; repeated points dropped.
    support = support[np.r_[True, support[1:] != support[:-1]]]
    if len(support) > 1 and support[0] == support[-1]:
        support = support[:-1]
    if len(support) < 3:
        return np.zeros(len(p), bool)
    a = p[support]
    e = np.roll(a, -1, axis=0) - a
    cross = e[:, None, 0] * (p[None, :, 1] - a[:, None, 1]) - e[:, None, 1] * (
        p[None, :, 0] - a[:, None, 0]
    )
    return np.all(cross > 0, axis=0)


def min_area_yaw(points) -> float:
    """The yaw in ``[0, pi / 2)`` that aligns the minimum-area bounding rectangle of the x/y
    projection of ``points: [M, 3]`` (or ``[M, 2]``) with the axes: turned by it (``R_z(yaw)
    p``, the turn :func:`~repair_jax.repair.frame.bbox_frame` applies), its axis-aligned
    bounding box has the least area. Exact: the rectangle has a side on a hull edge (Freeman and
    Shapira 1975), so every hull edge's direction is tried. Points on a line give the yaw that
    lays the line along an axis; fewer than 2 distinct points give 0.0."""
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"min_area_yaw: points must be [M, 3] or [M, 2], got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("min_area_yaw: points contain NaN or inf")
    hull = convex_hull_2d(p[:, :2])
    if len(hull) < 2:
        return 0.0
    edges = np.roll(hull, -1, axis=0) - hull
    edges = edges[np.linalg.norm(edges, axis=1) > 0]
    # Turning by -phi lays an edge of direction phi along x.
    yaws = np.mod(-np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    x = hull[:, 0][None] * c - hull[:, 1][None] * s
    y = hull[:, 0][None] * s + hull[:, 1][None] * c
    area = (x.max(1) - x.min(1)) * (y.max(1) - y.min(1))
    return float(yaws[int(np.argmin(area))])


def snapped_yaws(observed, staying, repaired, chosen_yaw: float, tilt=None) -> np.ndarray:
    """``[5]`` candidate yaws for an object whose repair was chosen at ``chosen_yaw``.

    Args:
      observed: ``[M, 3]`` the object's observed (damaged) cloud, in the input's frame.
      staying: ``[M', 3]`` the points of the segments the chosen repair leaves in place (the
        one-motion prior drops their poses); ``observed`` is used when it has fewer than
        :data:`MIN_POINTS`.
      repaired: ``[M, 3]`` the observed cloud with the chosen repair applied.
      chosen_yaw: the chosen hypothesis' yaw (radians, as :func:`~repair_jax.repair.frame.
        bbox_frame` takes it).
      tilt: ``[3, 3]`` the chosen hypothesis' tilt (None: the input is z-up); the rectangles
        are taken after it.

    Returns:
      The four quarter turns of :func:`min_area_yaw` of ``staying`` (the facing is known up to
      a quarter turn), then the quarter turn of :func:`min_area_yaw` of ``repaired`` nearest
      ``chosen_yaw``.
    """
    staying = np.asarray(staying, np.float64).reshape(-1, 3)
    if len(staying) < MIN_POINTS:
        staying = np.asarray(observed, np.float64).reshape(-1, 3)
    turn = np.eye(3) if tilt is None else np.asarray(tilt, np.float64)
    quarter = np.pi / 2 * np.arange(4)
    stay = min_area_yaw(staying @ turn.T) + quarter
    whole = min_area_yaw(np.asarray(repaired, np.float64).reshape(-1, 3) @ turn.T) + quarter
    gap = np.abs(np.mod(whole - chosen_yaw + np.pi, 2 * np.pi) - np.pi)
    return np.concatenate([stay, whole[np.argmin(gap)][None]])


#: Snapping of a checkpoint whose config records no ``inference.snap`` (the shipped ``chairs``
#: and ``tables`` record True, ``mugs`` False: measured, ``docs/any_frame/snap/``).
DEFAULT_SNAP = False


def resolve_snap(snap, config: dict | None) -> bool:
    """Whether a model's any-frame prediction snaps (``predict_any_frame(snap=...)``): ``snap``
    when given (checked), else its checkpoint ``config``'s ``inference.snap``, else
    :data:`DEFAULT_SNAP`."""
    return resolve_recorded(snap, config, "snap", checked_snap)


def checked_snap(snap) -> bool:
    """``Repairer(snap=...)``: None gives :data:`DEFAULT_SNAP`; True or False is kept; anything
    else (``"yes"``, 1) is a ``ValueError``."""
    if snap is None:
        return DEFAULT_SNAP
    if not isinstance(snap, (bool, np.bool_)):
        raise ValueError(f"snap must be True, False or None (the checkpoint's), got {snap!r}")
    return bool(snap)


#: ``predict_any_frame(facing_prior=...)``: ``"none"``, or ``"top"``: the highest quarter of
#: the object's height sits on its back side (a chair's back), which the models' frame puts
#: at -y; a hypothesis whose frame turns that side more than :data:`TOP_WINDOW_DEG` off -y is
#: ruled out (measured for the shipped ``chairs``: ``docs/any_frame/facing_prior/``); or
#: ``"handle"``: a mug's handle sits off its body, which the models' frame puts at +x; a
#: hypothesis that leaves every segment off the body more than :data:`HANDLE_WINDOW_DEG` off +x
#: is ruled out (:func:`handle_sides`; measured for ``mugs``: ``docs/any_frame/handle_prior/``).
FACING_PRIORS = ("none", "top", "handle")
#: The prior of a checkpoint whose config records no ``inference.facing_prior``.
DEFAULT_FACING_PRIOR = "none"
#: ``"top"``: the points above this fraction of the cloud's height are its top.
TOP_FRACTION = 0.75
#: ``"top"`` rules nothing out unless the top's centroid is off the whole cloud's (in x/y) by at
#: least this fraction of the points' RMS x/y distance from their centroid (a stool's or a
#: table's top is centred: no side to read).
TOP_MIN_OFFSET = 0.25
#: ``"top"``: half a quarter turn, so that the prior decides between quarter turns (the
#: mistake it is for) and leaves finer choices to the score.
TOP_WINDOW_DEG = 45.0
#: Added to the score of a ruled-out hypothesis (the scores are mean motions in the frame's
#: units, under 1 for any repair of an object of extent 1): it loses to every hypothesis kept,
#: and if every one is ruled out the score still ranks them.
PRIOR_PENALTY = 1.0e3
#: ``"handle"``: a segment is off the body when its x/y centroid is this fraction of the body's
#: RMS x/y radius from the body's (a mug's bottom or rim is centred on it: no side to read).
HANDLE_MIN_OFFSET = 0.5
#: ``"handle"``: a hypothesis is kept when some segment off the body is within this angle of +x.
HANDLE_WINDOW_DEG = 45.0


def top_side(points, point_mask, part_mask) -> tuple[np.ndarray, np.ndarray]:
    """Where an object's top sits, seen from above.

    Args:
      points: ``[B, P, N, 3]`` padded objects (z up); point_mask: ``[B, P, N]``; part_mask:
        ``[B, P]``.

    Returns:
      ``angle [B]``: the direction (degrees in ``(-180, 180]``, 0 along -y, positive towards
      +x) of the x/y offset of the centroid of the points above :data:`TOP_FRACTION` of the
      cloud's height from the centroid of all its points; ``offset [B]``: that offset's length
      over the points' RMS x/y distance from their centroid (turn, scale and offset invariant).
    """
    p = np.asarray(points, np.float64)
    real = np.asarray(point_mask, bool) & np.asarray(part_mask, bool)[..., None]
    p = p.reshape(p.shape[0], -1, 3)
    real = real.reshape(real.shape[0], -1)
    z = p[..., 2]
    lo = np.where(real, z, np.inf).min(1, keepdims=True)
    hi = np.where(real, z, -np.inf).max(1, keepdims=True)
    top = real & (z >= lo + TOP_FRACTION * (hi - lo))

    def centroid(mask):  # padding is never read: np.where, not a product (NaN * 0 is NaN)
        total = np.where(mask[..., None], p[..., :2], 0.0).sum(1)
        return total / np.maximum(mask.sum(1), 1)[:, None]

    middle = centroid(real)
    v = centroid(top) - middle
    # The RMS x/y distance of the points from their centroid: a size no turn changes.
    d2 = np.where(real, ((p[..., :2] - middle[:, None]) ** 2).sum(-1), 0.0)
    radius = np.sqrt(d2.sum(1) / np.maximum(real.sum(1), 1))
    radius = np.maximum(radius, 1e-12)
    return np.degrees(np.arctan2(v[:, 0], -v[:, 1])), np.linalg.norm(v, axis=1) / radius


def handle_sides(points, point_mask, part_mask) -> tuple[np.ndarray, np.ndarray]:
    """Where the segments off an object's body sit, seen from above.

    The body is the segment whose points spread most (RMS 3-D distance from its centroid: a turn
    about any axis keeps it). Every other segment is seen from the body's x/y centroid.

    Args:
      points: ``[B, P, N, 3]`` padded objects (z up); point_mask: ``[B, P, N]``; part_mask:
        ``[B, P]``.

    Returns:
      ``angle [B, P]``: each segment's direction from the body (degrees in ``(-180, 180]``, 0
      along +x, positive towards +y; 0 for the body and padding); ``offset [B, P]``: its x/y
      distance from the body over the body's RMS x/y radius (0 for the body and for padding).
      Turn, scale and offset invariant.
    """
    p = np.asarray(points, np.float64)
    real = np.asarray(point_mask, bool) & np.asarray(part_mask, bool)[..., None]
    count = real.sum(-1)  # [B, P]
    # Padding is never read: np.where, not a product (NaN * 0 is NaN).
    centre = np.where(real[..., None], p, 0.0).sum(-2) / np.maximum(count, 1)[..., None]
    d = p - centre[..., None, :]
    spread = np.where(real, (d**2).sum(-1), 0.0).sum(-1) / np.maximum(count, 1)
    spread = np.where(count > 0, spread, -1.0)
    body = np.argmax(spread, axis=1)  # [B]
    rows = np.arange(p.shape[0])
    radius2 = np.where(real[rows, body], (d[rows, body, :, :2] ** 2).sum(-1), 0.0).sum(-1)
    radius = np.maximum(np.sqrt(radius2 / np.maximum(count[rows, body], 1)), 1e-12)
    v = centre[..., :2] - centre[rows, body, None, :2]  # [B, P, 2]
    off = np.where(count > 0, np.linalg.norm(v, axis=-1) / radius[:, None], 0.0)
    off[rows, body] = 0.0
    angle = np.where(off > 0, np.degrees(np.arctan2(v[..., 1], v[..., 0])), 0.0)
    return angle, off


def facing_prior_penalty(stacked, facing_prior: str) -> np.ndarray:
    """``[B']`` what ``facing_prior`` adds to the hypothesis scores of ``stacked`` (padded
    objects, each in one hypothesis' frame): 0, or :data:`PRIOR_PENALTY` for a hypothesis
    ruled out (``"top"``: its :func:`top_side` offset at least :data:`TOP_MIN_OFFSET` and its
    angle more than :data:`TOP_WINDOW_DEG` off -y; ``"handle"``: some segment of
    :func:`handle_sides` at least :data:`HANDLE_MIN_OFFSET` off the body, and none of those
    within :data:`HANDLE_WINDOW_DEG` of +x)."""
    count = np.asarray(stacked.points).shape[0]
    prior = checked_facing_prior(facing_prior)
    if prior == "none":
        return np.zeros(count)
    if prior == "handle":
        angle, offset = handle_sides(stacked.points, stacked.point_mask, stacked.part_mask)
        off_body = offset >= HANDLE_MIN_OFFSET
        near = off_body & (np.abs(angle) <= HANDLE_WINDOW_DEG)
        out = off_body.any(1) & ~near.any(1)  # nothing off the body: nothing ruled out
        return np.where(out, PRIOR_PENALTY, 0.0)
    angle, offset = top_side(stacked.points, stacked.point_mask, stacked.part_mask)
    out = (offset >= TOP_MIN_OFFSET) & (np.abs(angle) > TOP_WINDOW_DEG)
    return np.where(out, PRIOR_PENALTY, 0.0)


def checked_facing_prior(facing_prior) -> str:
    """``Repairer(facing_prior=...)``: None gives :data:`DEFAULT_FACING_PRIOR`; a name of
    :data:`FACING_PRIORS` is kept; anything else is a ``ValueError`` naming the valid ones."""
    return checked_name(facing_prior, FACING_PRIORS, DEFAULT_FACING_PRIOR, "facing_prior")


def resolve_facing_prior(facing_prior, config: dict | None) -> str:
    """A model's facing prior: ``facing_prior`` when given (checked), else its checkpoint
    ``config``'s ``inference.facing_prior``, else :data:`DEFAULT_FACING_PRIOR`."""
    return resolve_recorded(facing_prior, config, "facing_prior", checked_facing_prior)
