"""The robust affine fit both refinements use (corners' motion, dense flow): three passes by
normal equations, each dropping the worst residuals; and the quick percentile it trims by."""
from __future__ import annotations

import numpy as np


def quantile(r: np.ndarray, q: float) -> float:
    """np.percentile(r, 100 q) (its default linear interpolation) by np.partition: ~10x quicker on
    the 20000 residuals of a flow fit."""
    x = (len(r) - 1) * q
    k = int(np.floor(x))
    k1 = min(k + 1, len(r) - 1)
    p = np.partition(r, (k, k1))
    return float(p[k] + (p[k1] - p[k]) * (x - k))


def robust_affine(xs, ys, fx, fy, gx, gy, g2, size: tuple[int, int], along_gradient: bool, min_n: int = 100) -> np.ndarray | None:
    """The affine (3x3) p -> p + flow(p) fitted to the flow at pixels (xs, ys), robustly: three passes,
    each dropping the residuals above the 80th percentile (and above 1 px, or 0.5 px along the gradient).
    along_gradient: fit the flow's component along the image gradient only - on an edge, flow along the
    edge is unobserved (the aperture problem) and DIS fills it from neighbours, which biases a full fit
    on scenes of flat surfaces whose texture is their edges.

    Solved by normal equations (6x6; numpy's lstsq, an SVD, was ~2 ms per solve and 12 solves a call)
    in coordinates centred on the image and scaled to about +-1, which keeps them well conditioned; the
    residual tests are in pixels, as before."""
    c = np.array([size[0] / 2.0, size[1] / 2.0])
    sc = max(size) / 2.0
    x, y = (xs - c[0]) / sc, (ys - c[1]) / sc
    qx, qy = x + fx / sc, y + fy / sc
    one = np.ones_like(x)
    if along_gradient:
        gn = np.sqrt(g2)
        ux, uy = gx / gn, gy / gn
        X = np.stack([ux * x, ux * y, ux, uy * x, uy * y, uy], 1)
        T = ux * qx + uy * qy
    else:
        X = np.stack([x, y, one], 1)
        T = np.stack([qx, qy], 1)
    m = np.ones(len(x), bool)
    for it in range(3):
        if m.sum() < min_n:
            return None
        Xm = X[m]
        try:
            D = np.linalg.solve(Xm.T @ Xm, Xm.T @ T[m])
        except np.linalg.LinAlgError:
            return None
        if it == 2:
            break
        e = X @ D - T
        r = (np.abs(e) if along_gradient else np.hypot(e[:, 0], e[:, 1])) * sc
        m = r < max(0.5 if along_gradient else 1.0, quantile(r[m], 0.8))
    An = np.vstack([D.reshape(2, 3), [0, 0, 1]]) if along_gradient else np.vstack([D.T, [0, 0, 1]])
    N = np.array([[1 / sc, 0, -c[0] / sc], [0, 1 / sc, -c[1] / sc], [0, 0, 1]])
    return np.linalg.solve(N, An @ N)   # back to pixels: N^-1 An N
