"""A checkpoint's recorded inference choices (``config.json``'s ``inference`` block).

Every any-frame option of :class:`repair_jax.Repairer` (``refine``, ``snap``, ``score``,
``facing_prior``) resolves the same way: the value given, else the one its checkpoint recorded
(the choice a measurement made, ``docs/any_frame/``), else the option's default; each is
checked by the option's own ``checked_*`` function. ``frame`` and ``yaw_hypotheses`` are checked
here (:func:`checked_frame`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def resolve_recorded(given, config: dict | None, key: str, checked: Callable[[Any], Any]):
    """``checked(given)`` when ``given`` is not None, else ``checked`` of ``config``'s
    ``inference[key]`` when it records one, else ``checked(None)`` (the option's default). A
    corrupt recorded value is refused by ``checked`` as a given one would be."""
    if given is None:
        recorded = ((config or {}).get("inference") or {}).get(key)
        if recorded is not None:
            return checked(recorded)
    return checked(given)


def checked_name(value, names: tuple[str, ...], default: str, what: str) -> str:
    """``value`` if it is one of ``names``; None gives ``default``; anything else is a
    ``ValueError`` naming the option ``what`` and the valid names."""
    if value is None:
        return default
    if not isinstance(value, str) or value not in names:
        raise ValueError(f"{what} must be one of {names} or None (the checkpoint's), got {value!r}")
    return value


#: ``Repairer(yaw_hypotheses=None)`` takes a checkpoint's ``inference.yaw_hypotheses``, else this.
DEFAULT_YAW_HYPOTHESES = 16

#: ``Repairer(frame=...)`` choices.
FRAMES = ("auto", "any", "facing", "given", "so3")


def checked_frame(frame: str, hypotheses, config: dict) -> tuple[str, int]:
    """``(frame, yaw hypotheses)`` with ``"auto"`` and None resolved from the checkpoint's
    ``config``; ``ValueError`` naming the choices otherwise."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {', '.join(map(repr, FRAMES))}, got {frame!r}")
    trained = (config.get("repair_config") or {}) if config else {}
    if frame == "auto":
        frame = "any" if trained.get("frame_jitter_deg") is not None else "given"
    if hypotheses is None:
        inference_cfg = (config.get("inference") or {}) if config else {}
        hypotheses = int(inference_cfg.get("yaw_hypotheses") or DEFAULT_YAW_HYPOTHESES)
    if isinstance(hypotheses, bool) or int(hypotheses) != hypotheses or hypotheses < 1:
        raise ValueError(f"yaw_hypotheses must be an integer >= 1, got {hypotheses!r}")
    return frame, int(hypotheses)


#: ``Repairer(up_hypotheses=...)`` choices (``frame="so3"``): :func:`repair_jax.repair.up.up_axes`.
UP_HYPOTHESES = ("pca", "hull", "hull+pca")

#: ``Repairer(up_hypotheses=None)`` takes this: on 64 validation chairs / tables / mugs turned in
#: SO(3) it placed the moved part 85.9% / 85.9% / 48.4% of the time against 82.8% / 82.8% /
#: 48.4% with ``"hull"``, at twice the cost (``docs/any_frame/so3/``).
DEFAULT_UP_HYPOTHESES = "hull+pca"


def checked_up_hypotheses(value) -> str:
    """``value`` if it is one of :data:`UP_HYPOTHESES` (None: :data:`DEFAULT_UP_HYPOTHESES`),
    else a ``ValueError`` naming them."""
    return checked_name(value, UP_HYPOTHESES, DEFAULT_UP_HYPOTHESES, "up_hypotheses")
