"""``DamageSampler(k, rows)``: a process's rows of global batch ``k`` are exactly those rows of
the whole batch, and the whole batch is still the one stream ``(seed, k)`` drawn row by row."""

import numpy as np
import pytest

from repair_jax import parallel, repair
from repair_jax.data import datasets
from repair_jax.data.damage import DamageConfig
from repair_jax.parts import Budgets

BUDGETS = Budgets(num_points=512, max_parts=16, points_per_part=32, adjacency="contact")
SETTINGS = {  # name: DamageSampler keywords
    "one part": {},
    "extra parts": dict(extra_damage=0.5),
    "any frame": dict(extra_damage=0.3, frame_jitter_deg=30.0),
    "residual": dict(extra_damage=0.3, frame_jitter_deg=30.0, fine_damage=0.5),
}


@pytest.fixture(scope="module")
def stored():
    """Five stored objects of ``all`` (chair, table, mug, ...), gt-segmented."""
    objs = [datasets.build_object("all", i, 0, "gt", BUDGETS, False) for i in range(5)]
    return {k: np.stack([o[k] for o in objs]) for k in objs[0]}


def _assert_equal(a: repair.RepairBatch, b: repair.RepairBatch) -> None:
    for name, x, y in zip(a._fields, a, b, strict=True):
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_rows_are_those_of_the_whole_batch(stored, setting):
    sampler = repair.DamageSampler(stored, 6, 3, DamageConfig(), BUDGETS, **SETTINGS[setting])
    for step in (0, 7):
        whole = sampler(step)
        assert whole.points.shape == (6, 16, 32, 3)
        for rows in (slice(0, 3), slice(3, 6), slice(2, 4), slice(5, 6), slice(0, 6)):
            _assert_equal(sampler(step, rows), repair.RepairBatch(*(f[rows] for f in whole)))
    # Rows differ from each other and from another step's (the rows are not one row repeated).
    assert not np.array_equal(whole.points[0], whole.points[1])
    assert not np.array_equal(sampler(0).points, sampler(7).points)


@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_whole_batch_is_one_stream_drawn_row_by_row(stored, setting):
    # The definition from before rows existed: the objects, then each row's example from the
    # same generator in turn. Drawing every row before building any must not reorder it.
    sampler = repair.DamageSampler(stored, 6, 3, DamageConfig(), BUDGETS, **SETTINGS[setting])
    rng = np.random.default_rng([3, 5])
    objects = rng.integers(5, size=6)
    reference = repair.stack([sampler.example(int(i), rng) for i in objects])
    _assert_equal(sampler(5), reference)


def test_a_process_of_one_builds_every_row_and_empty_rows_are_an_error(stored):
    sampler = repair.DamageSampler(stored, 4, 0, DamageConfig(), BUDGETS)
    rows = parallel.process_rows(4, parallel.data_mesh())
    _assert_equal(sampler(2, rows), sampler(2))
    with pytest.raises(ValueError, match="empty"):
        sampler(2, slice(4, 4))
