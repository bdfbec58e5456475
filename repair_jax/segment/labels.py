"""Labelings of points: contiguous relabelling and the adjusted Rand index (numpy, no
scikit-learn), the agreement measure a segmentation is scored by against the ground truth."""

from __future__ import annotations

import numpy as np


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index (Hubert & Arabie 1985) of two labelings of the same points.

    ``labels_true, labels_pred: [N] int`` (any integer values). 1.0 for identical partitions up
    to a renaming of the labels, about 0.0 for independent ones (can be negative). When both
    labelings put every point in one cluster (or each point alone), the index is 1.0.
    """
    a = np.asarray(labels_true).reshape(-1)
    b = np.asarray(labels_pred).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"labelings differ in length: {a.shape[0]} vs {b.shape[0]}")
    n = a.shape[0]
    if n < 2:
        return 1.0
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1), dtype=np.int64)
    np.add.at(table, (ai, bi), 1)

    def pairs(x: np.ndarray) -> float:
        x = x.astype(np.float64)
        return float(np.sum(x * (x - 1.0) / 2.0))

    index = pairs(table)
    sum_a = pairs(table.sum(axis=1))
    sum_b = pairs(table.sum(axis=0))
    total = n * (n - 1) / 2.0
    expected = sum_a * sum_b / total
    maximum = (sum_a + sum_b) / 2.0
    if maximum == expected:  # both trivial (one cluster each, or all singletons)
        return 1.0
    return float((index - expected) / (maximum - expected))


def relabel_contiguous(part_ids: np.ndarray) -> np.ndarray:
    """Map the ids in ``part_ids: [N] int`` to ``0..K-1`` in increasing order. ``[N] int32``."""
    _, inverse = np.unique(np.asarray(part_ids).reshape(-1), return_inverse=True)
    return inverse.astype(np.int32)
