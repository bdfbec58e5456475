"""A checkpoint's recorded inference choices (``config.json``'s ``inference`` block).

Every any-frame option of :class:`repair_jax.Repairer` (``refine``, ``snap``, ``score``,
``facing_prior``) resolves the same way: the value given, else the one its checkpoint recorded
(the choice a measurement made, ``docs/any_frame/``), else the option's default; each is
checked by the option's own ``checked_*`` function.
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
