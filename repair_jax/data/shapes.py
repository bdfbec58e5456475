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

Varieties (``variety=``): ``"base"``, the objects above, bit for bit as before varieties
existed; ``"real"`` (:mod:`repair_jax.data.variety`), from a separate RNG stream: half of the
objects base, half the part granularities of real meshes, which add the part names chairs
``back_post_*, back_rail, back_midrail, back_slat_*`` (a back in pieces; posts that run down to
the floor), ``column, base`` (office chairs), ``foot_ring`` (stools, which have no back);
tables ``stretcher_*``, ``top.0, top.1, ...`` (a top of boards); mugs ``bottom`` (the floor of a
bottomless tube body as its own part); and, anywhere, merged parts ``a+b`` and split parts
``name.0, name.1``; ``"real2"``, the same plus squat stools and tables on a ``floor_plate``;
``"real3"``, ``"real2"`` plus chairs with seat rails ``rail_*`` and upholstered armchairs
(``base, shell, seat_cushion, back_cushion``).

Out-of-distribution variants (seed thesis section 5.5.1): ``extra_parts`` redundant legs under
the seat/top (vertical, at positions clear of every other leg, stretcher and apron) or extra
handles around the mug body at other angles and heights (clear of the other handles).

Layout: mesh primitives in ``data.primitives``, legs shared by chairs and tables in
``data.legs``, one module per class (``data.chairs``, ``data.tables``, ``data.mugs``, each with
its OOD extra parts); this module holds the public API and ``python -m repair_jax.data.shapes``,
which checks the generators over consecutive seeds.
"""

from __future__ import annotations

import re

import numpy as np
import trimesh

from repair_jax.data import chairs, mugs, tables
from repair_jax.data import variety as variety_lib
from repair_jax.data.legs import extra_legs
from repair_jax.objects import (
    PartedObject,
    _normalisation,
    mesh_problems,
    solid_bodies,
    validate_mesh,
)

CLASSES = ("chair", "table", "mug")

_BUILDERS = {"chair": chairs.chair, "table": tables.table, "mug": mugs.mug}


VARIETIES = variety_lib.VARIETIES


def generate(label: str, seed: int, *, extra_parts: int = 0, variety: str = "base") -> PartedObject:
    """One procedural object of class ``label``, deterministic in ``seed``.

    Args:
      label: one of ``CLASSES``.
      seed: a non-negative integer.
      extra_parts: number of redundant legs (chair, table) or handles (mug) pasted where they do
        not change the class (the seed's out-of-distribution variants); 0 for the plain object.
      variety: ``"base"`` (the original generators, bit for bit), ``"real"`` (half of the
        objects base, half the part granularities of real meshes, :mod:`~.variety`; drawn from
        the separate stream ``[seed, class_id, 2]``), ``"real2"`` (``"real"`` plus squat
        stools and tables on floor plates) or ``"real3"`` (``"real2"`` plus chairs with seat
        rails and upholstered armchairs).
    Returns:
      a PartedObject whose first parts are those of ``generate(label, seed, variety=variety)``.
    """
    if variety not in VARIETIES:
        raise ValueError(f"unknown variety {variety!r}; expected one of {VARIETIES}")
    if label not in _BUILDERS:
        raise ValueError(f"unknown class {label!r}; expected one of {CLASSES}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if int(extra_parts) != extra_parts or extra_parts < 0:
        raise ValueError(f"extra_parts must be a non-negative integer, got {extra_parts!r}")
    class_id = CLASSES.index(label)
    rng = np.random.default_rng([int(seed), class_id])
    if variety == "base":
        parts, support = _BUILDERS[label](rng)
    else:
        variant_rng = np.random.default_rng([int(seed), class_id, 2])
        kinds = variety_lib.KINDS_BY_VARIETY[variety]
        parts, support, _ = variety_lib.real(label, rng, variant_rng, _BUILDERS[label], kinds)
    if extra_parts:
        extra_rng = np.random.default_rng([int(seed), class_id, 1])
        if label == "mug":
            parts += mugs.extra_handles(extra_rng, support, int(extra_parts))
        else:
            z_floor = float(min(m.bounds[0, 2] for _, m in parts))
            start = _next_index(parts, "leg")
            parts += extra_legs(extra_rng, support, int(extra_parts), z_floor, start)
    n_base = len(parts) - int(extra_parts)
    transform = _normalisation([m for _, m in parts[:n_base]])
    name = f"{label}-{int(seed):05d}" + (f"-ood{int(extra_parts)}" if extra_parts else "")
    name += "" if variety == "base" else f"-{variety}"
    meshes = []
    for part_name, mesh in parts:
        mesh.apply_transform(transform)
        meshes.append(validate_mesh(mesh, where=f"{name}/{part_name}"))
    return PartedObject(label, tuple(n for n, _ in parts), tuple(meshes), name)


def _next_index(parts, prefix: str) -> int:
    """One more than the largest ``i`` of a ``<prefix>_<i>`` in the part names (merged names
    ``a+b`` and split ones ``name.k`` included); the count of such parts for base objects."""
    pattern = re.compile(rf"(?:^|\+){prefix}_(\d+)")
    found = [int(m) for name, _ in parts for m in pattern.findall(name)]
    return max(found, default=-1) + 1


def generate_many(
    label: str, count: int, seed: int, *, ood: bool = False, variety: str = "base"
) -> list[PartedObject]:
    """``count`` objects; object i uses a seed derived from ``(seed, i)``. With ``ood=True`` each
    gets ``extra_parts`` drawn uniformly from 1..6 (also derived from ``(seed, i)``). ``variety``
    as in :func:`generate`."""
    if int(count) != count or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    out = []
    for i in range(int(count)):
        obj_seed = object_seed(seed, i)
        extra = ood_extra_parts(seed, i) if ood else 0
        out.append(generate(label, obj_seed, extra_parts=extra, variety=variety))
    return out


def object_seed(seed: int, index: int) -> int:
    """The seed ``generate_many(.., seed)`` uses for its object ``index``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def ood_extra_parts(seed: int, index: int) -> int:
    """The ``extra_parts`` (1..6) ``generate_many(.., seed, ood=True)`` gives object ``index``."""
    return int(np.random.default_rng([int(seed), int(index), 7]).integers(1, 7))


def check_generators(
    labels=CLASSES, seeds=range(1000), *, extra_parts: int = 0, variety: str = "base"
) -> list[str]:
    """Problems found over ``seeds``: a part that is not a clean solid (``mesh_problems``) or a
    union of parts (manifold engine) that is not one watertight body. Empty list when all pass.
    ``extra_parts < 0`` cycles 1..6 extra parts over the seeds; ``variety`` as in
    :func:`generate`."""
    problems = []
    for label in labels:
        for seed in seeds:
            extra = (seed % 6 + 1) if extra_parts < 0 else extra_parts
            obj = generate(label, seed, extra_parts=extra, variety=variety)
            for part, mesh in zip(obj.part_names, obj.meshes, strict=True):
                problems += [f"{obj.name}/{part}: {p}" for p in mesh_problems(mesh)]
            union = trimesh.boolean.union(list(obj.meshes), engine="manifold")
            bodies = solid_bodies(union)
            if not union.is_watertight or bodies != 1:
                problems.append(
                    f"{obj.name}: union watertight={union.is_watertight} bodies={bodies}"
                )
    return problems


def main(argv=None) -> None:
    """``python -m repair_jax.data.shapes --seeds N``: print the problems per class."""
    import argparse
    import time

    parser = argparse.ArgumentParser(description="Check the generators over consecutive seeds.")
    parser.add_argument("--seeds", type=int, default=1000)
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--labels", default=",".join(CLASSES))
    parser.add_argument("--extra-parts", type=int, default=0, help="-1: cycle 1..6")
    parser.add_argument("--variety", choices=VARIETIES, default="base")
    args = parser.parse_args(argv)
    for label in args.labels.split(","):
        t0 = time.perf_counter()
        seeds = range(args.start, args.start + args.seeds)
        found = check_generators(
            (label,), seeds, extra_parts=args.extra_parts, variety=args.variety
        )
        print(
            f"{label}: seeds {seeds.start}..{seeds.stop - 1} extra_parts={args.extra_parts} "
            f"variety={args.variety}: "
            f"{len(found)} problems, {time.perf_counter() - t0:.1f} s"
        )
        for line in found[:20]:
            print("  ", line)


if __name__ == "__main__":
    main()
