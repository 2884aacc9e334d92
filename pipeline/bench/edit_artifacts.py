"""The image operations the edit simulator composes: the dot, codecs, resampling to provider-native
sizes, colour and geometric changes, a hallucinated object, a distorted region, and re-framings."""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from ..task import PlacementTask

NEON = (57, 255, 20)

REFRAMINGS = ("crop_square", "pad_square", "reframe_3_2", "zoom_in", "rotate")

# provider-native output sizes by aspect (editor-apis.md section 1, 5)
NATIVE_SIZES = {
    "gemini": {16 / 9: (1376, 768), 4 / 3: (1200, 896), 1.0: (1024, 1024)},
    "qwen": {16 / 9: (1360, 768), 4 / 3: (1184, 896), 1.0: (1024, 1024)},
    "kontext": {16 / 9: (1392, 752), 4 / 3: (1184, 880), 1.0: (1024, 1024)},
}


def native_size(provider: str, w: int, h: int) -> tuple[int, int]:
    """The provider's output size for an input of w x h (the nearest aspect it answers in)."""
    sizes = NATIVE_SIZES[provider]
    a = min(sizes, key=lambda k: abs(np.log(k) - np.log(w / h)))
    return sizes[a]


_native = native_size   # the name server/demo.py imports


def draw_dot(img: np.ndarray, uv, radius: float, colour=NEON, alpha: float = 1.0) -> np.ndarray:
    """Anti-aliased filled disk at a sub-pixel position, alpha-blended."""
    sh = 4
    layer = np.zeros(img.shape[:2], np.uint8)
    c = (int(round(uv[0] * (1 << sh))), int(round(uv[1] * (1 << sh))))
    cv2.circle(layer, c, int(round(radius * (1 << sh))), 255, -1, cv2.LINE_AA, sh)
    a = (layer.astype(np.float32) / 255.0 * alpha)[..., None]
    out = img.astype(np.float32) * (1 - a) + np.asarray(colour, np.float32) * a
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _codec(img: np.ndarray, ext: str, quality: int) -> np.ndarray:
    flag = cv2.IMWRITE_JPEG_QUALITY if ext == ".jpg" else cv2.IMWRITE_WEBP_QUALITY
    ok, buf = cv2.imencode(ext, cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [flag, quality])
    assert ok
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _shift_zoom(img: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    h, w = img.shape[:2]
    s = float(rng.uniform(1.01, 1.03)) * (1 if rng.random() < 0.5 else -1)
    s = abs(s) if s > 0 else 1 / abs(s)
    tx, ty = (float(x) for x in rng.uniform(-4, 4, 2))
    M = np.array([[s, 0, (1 - s) * w / 2 + tx], [0, s, (1 - s) * h / 2 + ty]])
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), \
        {"zoom": round(s, 4), "shift_px": [round(tx, 2), round(ty, 2)]}


def _colour(img: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    gain = rng.uniform(0.9, 1.1, 3)
    off = rng.uniform(-12, 12, 3)
    gamma = float(rng.uniform(0.85, 1.15))
    x = (img.astype(np.float32) / 255.0) ** gamma * 255.0 * gain + off
    return np.clip(x, 0, 255).astype(np.uint8), {"gain": np.round(gain, 3).tolist(), "offset": np.round(off, 1).tolist(),
                                                 "gamma": round(gamma, 3)}


def _far_pixel(task: PlacementTask, uv, rng, min_dist: float) -> tuple[float, float]:
    """Another pixel on a surface (valid depth, facing up-ish), at least min_dist px from uv."""
    h, w = task.scene.height, task.scene.width
    d = task.scene.depth_m
    for _ in range(400):
        u, v = float(rng.uniform(40, w - 40)), float(rng.uniform(40, h - 40))
        if np.hypot(u - uv[0], v - uv[1]) >= min_dist and d[int(v), int(u)] > 0:
            return u, v
    return (uv[0] + min_dist if uv[0] + min_dist < w - 20 else uv[0] - min_dist), uv[1]


def _hallucinate(img: np.ndarray, uv, rng) -> tuple[np.ndarray, dict]:
    """Paste a shaded object of a colour the scene does not have near the dot."""
    h, w = img.shape[:2]
    out = img.copy()
    bw, bh = int(w * rng.uniform(0.06, 0.09)), int(h * rng.uniform(0.08, 0.12))
    ang = float(rng.uniform(0, 2 * np.pi))
    dist = 0.12 * w
    cx = int(np.clip(uv[0] + dist * np.cos(ang), bw, w - bw))
    cy = int(np.clip(uv[1] + dist * np.sin(ang), bh, h - bh))
    col = np.array([(230, 40, 200), (30, 200, 230), (250, 140, 0), (120, 60, 20)][int(rng.integers(4))], np.float32)
    yy, xx = np.mgrid[0:2 * bh, 0:2 * bw]
    ell = ((xx - bw) / bw) ** 2 + ((yy - bh) / bh) ** 2 <= 1.0
    shade = (0.6 + 0.4 * (1 - yy / (2 * bh)))[..., None]
    y0, x0 = cy - bh, cx - bw
    patch = out[y0:y0 + 2 * bh, x0:x0 + 2 * bw].astype(np.float32)
    patch[ell] = (col * shade)[ell]
    out[y0:y0 + 2 * bh, x0:x0 + 2 * bw] = np.clip(patch, 0, 255).astype(np.uint8)
    return out, {"bbox": [x0, y0, 2 * bw, 2 * bh], "colour": col.astype(int).tolist()}


def _distort(img: np.ndarray, uv, rng) -> tuple[np.ndarray, dict]:
    """Warp a textured region (away from the dot) with a smooth displacement field."""
    h, w = img.shape[:2]
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
    energy = cv2.blur(np.abs(cv2.Laplacian(g, cv2.CV_32F)), (61, 61))
    rw, rh = int(w * 0.22), int(h * 0.3)
    yy, xx = np.mgrid[0:h, 0:w]
    far = np.hypot(xx - uv[0], yy - uv[1]) > 0.08 * w + max(rw, rh) / 2
    inside = (xx > rw // 2) & (xx < w - rw // 2) & (yy > rh // 2) & (yy < h - rh // 2)
    e = np.where(far & inside, energy, -1)
    cy, cx = np.unravel_index(int(np.argmax(e)), e.shape)
    x0, y0 = cx - rw // 2, cy - rh // 2
    ry, rx = np.mgrid[0:rh, 0:rw].astype(np.float32)
    amp = float(rng.uniform(6, 10)) * w / 640
    win = np.sin(np.pi * rx / rw) * np.sin(np.pi * ry / rh)
    mx = rx + x0 + amp * win * np.sin(2 * np.pi * ry / (rh / 2.0))
    my = ry + y0 + amp * win * np.cos(2 * np.pi * rx / (rw / 2.0))
    out = img.copy()
    out[y0:y0 + rh, x0:x0 + rw] = cv2.remap(img, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_REFLECT)
    return out, {"bbox": [int(x0), int(y0), rw, rh], "amplitude_px": round(amp, 1)}


def _window(extent: int, size: int, keep: list[float], margin: float, centre: float | None = None) -> int:
    """Start of a window of `size` in [0, extent) as close to centred as possible that keeps every
    coordinate of `keep` at least `margin` inside (editors' crops are not always centred)."""
    x0 = (extent - size) / 2 if centre is None else centre - size / 2
    lo = max(k for k in keep) + margin - size   # the window must start at or after this...
    hi = min(k for k in keep) - margin          # ...and at or before this
    if lo <= hi:
        x0 = min(max(x0, lo), hi)
    return int(round(min(max(x0, 0), extent - size)))


def _affine_out(img: np.ndarray, M: np.ndarray, size: tuple[int, int], border=cv2.BORDER_REFLECT_101,
                value=(0, 0, 0)) -> np.ndarray:
    """img seen through M (2x3, input px -> output px) at `size`; area-filtered when shrinking."""
    scale = float(np.sqrt(abs(np.linalg.det(M[:, :2]))))
    src = img
    if scale < 0.999:  # shrink with an area filter first (as a resizer does), so the warp does not alias
        k = scale
        src = cv2.resize(img, (max(1, int(round(img.shape[1] * k))), max(1, int(round(img.shape[0] * k)))),
                         interpolation=cv2.INTER_AREA)
        S = np.array([[img.shape[1] / src.shape[1], 0, 0], [0, img.shape[0] / src.shape[0], 0], [0, 0, 1]])
        M = (np.vstack([M, [0, 0, 1]]) @ S)[:2]
    return cv2.warpAffine(src, M, size, flags=cv2.INTER_CUBIC, borderMode=border, borderValue=value)


def reframe(img: np.ndarray, kind: str, rng: np.random.Generator, keep: list[tuple[float, float]]
            ) -> tuple[np.ndarray, dict]:
    """One re-framing an editor may answer with. Returns the image and {kind, M (input px -> output
    px), size}; crops keep the points of `keep` (the dot(s), an added object) in view."""
    h, w = img.shape[:2]
    ku, kv = [p[0] for p in keep], [p[1] for p in keep]
    info: dict[str, Any] = {"kind": kind}
    border, value = cv2.BORDER_REFLECT_101, (0, 0, 0)
    if kind == "crop_square":        # an editor asked for 1:1, or one that only answers in 1024x1024
        side = min(w, h)
        x0, y0 = _window(w, side, ku, 0.06 * side), _window(h, side, kv, 0.06 * side)
        s = 1024 / side
        M, size = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]]), (1024, 1024)
    elif kind == "pad_square":       # letterboxed to a square
        side = max(w, h)
        s = 1024 / side
        M, size = np.array([[s, 0, (side - w) / 2 * s], [0, s, (side - h) / 2 * s]]), (1024, 1024)
        border = cv2.BORDER_CONSTANT
        value = (0, 0, 0) if rng.random() < 0.5 else (255, 255, 255)
        info["pad"] = list(value)
    elif kind == "reframe_3_2":      # a 4:3 or 16:9 input re-framed to 3:2 (1248x832)
        if w / h > 1.5:
            cw, ch = int(round(1.5 * h)), h
        else:
            cw, ch = w, int(round(w / 1.5))
        x0, y0 = _window(w, cw, ku, 0.05 * cw), _window(h, ch, kv, 0.05 * ch)
        s = 1248 / cw
        M, size = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]]), (1248, 832)
    elif kind == "zoom_in":          # zoomed by 6-10 %
        z = float(rng.uniform(1.06, 1.10))
        cw, ch = w / z, h / z
        x0 = _window(w, int(cw), ku, 0.04 * w, w / 2 + float(rng.uniform(-0.02, 0.02)) * w)
        y0 = _window(h, int(ch), kv, 0.04 * h, h / 2 + float(rng.uniform(-0.02, 0.02)) * h)
        M, size = np.array([[z, 0, -x0 * z], [0, z, -y0 * z]]), (w, h)
        info["zoom"] = round(z, 4)
    elif kind == "rotate":           # slightly rotated (2-3 degrees)
        ang = float(rng.uniform(2.0, 3.0)) * (1 if rng.random() < 0.5 else -1)
        M, size = cv2.getRotationMatrix2D((w / 2, h / 2), ang, 1.0), (w, h)
        info["angle_deg"] = round(ang, 3)
    else:
        raise ValueError(f"unknown re-framing {kind!r}")
    info["M"] = np.round(M, 6).tolist()
    info["size"] = list(size)
    return _affine_out(img, M, size, border, value), info


def _fits(kind: str, w: int, h: int, keep: list[tuple[float, float]]) -> bool:
    """Whether a cropping re-framing can keep all of `keep` in view."""
    if kind == "crop_square":
        side = min(w, h)
        return all(np.ptp([p[i] for p in keep]) < side * 0.85 for i in (0, 1))
    if kind == "reframe_3_2":
        cw, ch = (1.5 * h, h) if w / h > 1.5 else (w, w / 1.5)
        return np.ptp([p[0] for p in keep]) < 0.85 * cw and np.ptp([p[1] for p in keep]) < 0.85 * ch
    return True


def _reframed(img: np.ndarray, kind: str, rng, keep) -> tuple[np.ndarray, dict]:
    """A re-framing with the colour shift and codec a provider adds on the way."""
    img, colour = _colour(img, rng)
    out, info = reframe(img, kind, rng, keep)
    ext, q = (".jpg", int(rng.integers(70, 90))) if rng.random() < 0.5 else (".webp", int(rng.integers(65, 85)))
    info.update(colour=colour, codec=ext[1:], quality=q)
    return _codec(out, ext, q), info
