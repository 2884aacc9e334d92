"""Dense optical flow: the one place a DIS flow is configured (the dense refinement here and the
local-warp test of marker detection both take theirs from `dis_flow`), and the dense-flow
refinement of a keypoint estimate (`refine="dis"`, the method before Lucas-Kanade on corners)."""
from __future__ import annotations

import cv2
import numpy as np

from .affine_fit import robust_affine
from .config import RegistrationConfig
from .grey import Grey, edit_source, scaled_size


def dis_flow(preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST, *, finest_scale: int | None = None,
             patch_size: int | None = None, patch_stride: int | None = None, gd_iterations: int | None = None,
             vr_iterations: int | None = None) -> cv2.DISOpticalFlow:
    """A DIS optical flow: `preset`, with each setting given overriding the preset's (None keeps it)."""
    d = cv2.DISOpticalFlow_create(preset)
    for v, setter in ((finest_scale, d.setFinestScale), (patch_size, d.setPatchSize),
                      (patch_stride, d.setPatchStride), (gd_iterations, d.setGradientDescentIterations),
                      (vr_iterations, d.setVariationalRefinementIterations)):
        if v is not None:
            setter(int(v))
    return d


def refinement_flow(cfg: RegistrationConfig) -> cv2.DISOpticalFlow:
    """The DIS flow the dense refinement uses: cfg.flow_preset with the cfg.flow_* overrides."""
    return dis_flow(cfg.flow_preset, finest_scale=cfg.flow_finest_scale, patch_size=cfg.flow_patch,
                    patch_stride=cfg.flow_stride, gd_iterations=cfg.flow_gd_iterations,
                    vr_iterations=cfg.flow_vr_iterations)


def gradients(go: Grey, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gx, gy, gx^2 + gy^2) of the blurred grey copy at `size` (made once per image and size)."""
    key = ("grads", size)
    if key not in go.memo:
        af = cv2.GaussianBlur(go.at(size), (0, 0), 1.0).astype(np.float32)
        gx, gy = cv2.Sobel(af, cv2.CV_32F, 1, 0), cv2.Sobel(af, cv2.CV_32F, 0, 1)
        go.memo[key] = (gx, gy, gx * gx + gy * gy)
    return go.memo[key]


def grad2(go: Grey, size: tuple[int, int]) -> np.ndarray:
    """The squared gradient magnitude of `gradients`."""
    return gradients(go, size)[2]


def flow_refine(original, edited, A: np.ndarray, max_px: int = 640,
                edited_grey: np.ndarray | None = None, preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST,
                flow=None, normal: bool | str = False):
    """Refine A (input px -> raw edit px) by an affine fitted to the DIS optical flow between the
    input and the edit warped by A (robust: passes dropping the worst residuals; textured pixels
    only). Local edits are outliers of a global fit. Images or `Grey` copies. normal=True fits the
    flow along the gradient only; "both": [full fit, normal fit] from the same flow."""
    go = original if isinstance(original, Grey) else Grey(original)
    ge = edited if isinstance(edited, Grey) else Grey(edited if edited_grey is None else edited_grey)
    h, w = go.shape
    size, s = scaled_size(w, h, max_px)
    a = go.at(size)
    src, Ws = edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src, Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
    valid = cv2.warpAffine(np.full(src.shape, 255, np.uint8), Ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                           borderValue=0)
    flow = (flow or dis_flow(preset)).calc(a, b, None)
    keep = cv2.erode(valid, np.ones((17, 17), np.uint8)) > 0
    keep &= grad2(go, size) > 20.0 ** 2
    ys, xs = np.nonzero(keep)
    if len(xs) < 200:
        return None
    step = max(1, len(xs) // 20000)
    ys, xs = ys[::step], xs[::step]
    fx, fy = flow[ys, xs, 0].astype(np.float64), flow[ys, xs, 1].astype(np.float64)
    gx, gy, g2 = (g[ys, xs].astype(np.float64) for g in gradients(go, size))
    out = []
    for nrm in ((False, True) if normal == "both" else (bool(normal),)):
        D3 = robust_affine(xs, ys, fx, fy, gx, gy, g2, size, along_gradient=nrm)  # small input px -> small warped px
        if D3 is None:
            out.append(None)
            continue
        Ws3 = np.vstack([Ws, [0, 0, 1]])
        A_src = (Ws3 @ D3 @ np.diag([s, s, 1.0]))[:2]               # full input px -> (shrunk) edit px
        out.append(np.diag([ge.shape[1] / src.shape[1], ge.shape[0] / src.shape[0]]) @ A_src)
    return out if normal == "both" else out[0]
