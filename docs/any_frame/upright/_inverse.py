"""The inverse reading of a one-motion repair (shared by the probes of this folder)."""

import numpy as np

from repair_jax.data.damage import quat_to_matrix_np


def inverse_alternative(pts, pm, km, c, t, q):
    """Poses that keep the moving group fixed and move the largest other segment back."""
    moving = km & ((np.abs(t).sum(-1) > 0) | (np.abs(q - [1, 0, 0, 0]).sum(-1) > 0))
    if not moving.any() or (km & ~moving).sum() == 0:
        return None
    cnt = (pm & km[:, None]).sum(-1)
    j = int(np.argmax(np.where(moving, cnt, -1)))
    k = int(np.argmax(np.where(km & ~moving, cnt, -1)))
    r = quat_to_matrix_np(q[j])
    t2 = np.zeros_like(t)
    q2 = np.zeros_like(q)
    q2[:, 0] = 1
    q2[k] = q[j] * np.array([1, -1, -1, -1])
    t2[k] = r.T @ (c[k] - c[j] - t[j]) + c[j] - c[k]
    return t2.astype(np.float32), q2.astype(np.float32)
