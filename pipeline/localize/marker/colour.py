"""The global colour/lighting fit between the registered edit and the input, done before anything
is judged "greener" or "changed" (editors shift colours globally)."""
from __future__ import annotations

import numpy as np


def fit_colour(original: np.ndarray, edited: np.ndarray, exclude: np.ndarray) -> np.ndarray:
    """Per-channel gain/offset (3x4, for cv2.transform) mapping edited -> original colours (a global
    lighting/colour shift), robust to the edited regions."""
    keep = ~exclude
    step = max(1, int(np.sqrt(keep.size / 12000)))
    sel = keep[::step, ::step]
    xs = edited[::step, ::step][sel].astype(np.float32)    # (n, 3)
    ys = original[::step, ::step][sel].astype(np.float32)
    M = np.zeros((3, 4), np.float32)
    for c in range(3):
        x, y = xs[:, c], ys[:, c]
        gain, off = 1.0, 0.0
        for _ in range(2):  # refit once without the worst residuals (the edited regions)
            if len(x) < 10:
                break
            vx = float(x.var())
            gain = float(((x - x.mean()) * (y - y.mean())).mean() / vx) if vx > 1e-6 else 1.0
            off = float(y.mean() - gain * x.mean())
            r = np.abs(gain * x + off - y)
            k = int(0.8 * (len(r) - 1))  # the 80th percentile; partition is ~20x quicker than np.percentile
            m = r < max(8.0, float(np.partition(r, k)[k]))
            x, y = x[m], y[m]
        if not (0.3 < gain < 3.0):
            gain, off = 1.0, 0.0
        M[c, c], M[c, 3] = gain, off
    return M


def max_channel(x: np.ndarray) -> np.ndarray:
    """Per-pixel max over the 3 channels (numpy's .max(axis=2) is ~10x slower on HxWx3)."""
    return np.maximum(np.maximum(x[..., 0], x[..., 1]), x[..., 2])
