# ruff: noqa: E402, B905, E501, UP031
import numpy as np

A = np.linspace(0, np.pi / 2, 180, endpoint=False)


def areas(p):
    c, s = np.cos(A), np.sin(A)
    x = p[:, 0][None] * c[:, None] - p[:, 1][None] * s[:, None]
    y = p[:, 0][None] * s[:, None] + p[:, 1][None] * c[:, None]
    return (x.max(1) - x.min(1)) * (y.max(1) - y.min(1))


def ang(a):
    return (a + np.pi / 4) % (np.pi / 2) - np.pi / 4


def robust_yaw(ex):
    pts, pm, km = np.asarray(ex.points), np.asarray(ex.point_mask), np.asarray(ex.part_mask)
    votes = np.zeros(len(A))
    for k in np.where(km)[0]:
        p = pts[k][pm[k]]
        if len(p) < 3:
            continue
        ar = areas(p)
        if ar.max() <= 0:
            continue
        conf = 1 - ar.min() / ar.max()
        d = ang(A - A[np.argmin(ar)])
        votes += len(p) * conf * np.exp(-0.5 * (np.degrees(d) / 2.0) ** 2)
    # bbox_frame turns points by R(yaw); min-area angle a aligns them: yaw = a
    return A[int(np.argmax(votes))]
