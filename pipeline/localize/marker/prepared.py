"""The input's share of detection (`PreparedInput`), made on demand or all at once before the
edit arrives (`prepare_input`), and the typed check of an image argument."""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from ...errors import InputError
from ..registration import Grey, prepare_grey
from .config import MarkerConfig, registration_config


class PreparedInput:
    """The input image and what marker detection derives from it alone: its grey copies, keypoints,
    corners and gradients (registration), its analysis-size copy, local range, blur and texture mask
    (the change tests). Each is made once, on demand; `prepare_input` makes them all at once, so a
    caller can do it while the model call is in flight (~11 ms at 1280x720 then off the time from
    the answer to the marker). Detection is the same with a prepared input or a bare image. Plain
    arrays and dicts: it pickles into a worker process."""

    def __init__(self, rgb: np.ndarray):
        self.rgb = check_image(rgb, "original image")
        self.grey = Grey(self.rgb)
        self._memo: dict[tuple, Any] = {}
        h, w = self.rgb.shape[:2]
        s = min(1.0, 640.0 / w)       # the analysis size: <= 640 px wide (coarse decisions)
        self.analysis_scale = s
        self.analysis_size = (max(16, int(round(w * s))), max(16, int(round(h * s))))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.rgb.shape

    # What crosses to a worker process: the image and what is costly to make. The large copies that
    # are quick to make again (the full grey, its G channel, the analysis copy, its range and blur:
    # ~2.5 ms at 1280x720) stay behind - 8.8 -> 4.0 MB, and ~14 -> ~5 ms to send to a worker here.
    _CARRIED = ("textured",)

    def __getstate__(self) -> dict:
        st = self.__dict__.copy()
        st["_memo"] = {k: v for k, v in self._memo.items() if k[0] in self._CARRIED}
        st["grey"] = (self.grey._at, self.grey.memo)
        return st

    def __setstate__(self, st: dict) -> None:
        at, memo = st.pop("grey")
        self.__dict__.update(st)
        self.grey = Grey(self.rgb)
        self.grey._at, self.grey.memo = at, memo

    def _get(self, key: tuple, make):
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def small(self, im: np.ndarray) -> np.ndarray:
        """An input-grid image at the analysis size."""
        return cv2.resize(im, self.analysis_size, interpolation=cv2.INTER_AREA) if self.analysis_scale < 1.0 else im

    def rgb_small(self) -> np.ndarray:
        return self._get(("rgb_small",), lambda: self.small(self.rgb))

    def green(self) -> np.ndarray:
        """The input's G channel (full size)."""
        return self._get(("green",), lambda: cv2.extractChannel(self.rgb, 1))

    def local_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(3x3 minimum, 3x3 maximum) of the analysis copy, per channel."""
        k3 = np.ones((3, 3), np.uint8)
        return self._get(("range3",), lambda: (cv2.erode(self.rgb_small(), k3), cv2.dilate(self.rgb_small(), k3)))

    def blurred_small(self) -> np.ndarray:
        return self._get(("blur1",), lambda: cv2.GaussianBlur(self.rgb_small(), (0, 0), 1.0))

    def grey_small(self) -> np.ndarray:
        return self._get(("grey_small",), lambda: cv2.cvtColor(self.rgb_small(), cv2.COLOR_RGB2GRAY))

    def textured(self, texture: float) -> np.ndarray:
        """Where the analysis copy's blurred grey gradient exceeds `texture`, dilated by 2 px (uint8 0/1)."""
        def make():
            af = cv2.GaussianBlur(self.grey_small(), (0, 0), 1.0)
            grad2 = cv2.Sobel(af, cv2.CV_32F, 1, 0, ksize=3) ** 2 + cv2.Sobel(af, cv2.CV_32F, 0, 1, ksize=3) ** 2
            return cv2.dilate((grad2 > texture ** 2).astype(np.uint8), np.ones((5, 5), np.uint8))
        return self._get(("textured", float(texture)), make)


def prepare_input(original_rgb: np.ndarray | PreparedInput, cfg: "MarkerConfig | None" = None) -> PreparedInput:
    """Everything detect_marker derives from the input alone, made now (see PreparedInput)."""
    cfg = cfg or MarkerConfig()
    prep = original_rgb if isinstance(original_rgb, PreparedInput) else PreparedInput(original_rgb)
    if cfg.register:
        prepare_grey(prep.grey, registration_config(cfg))
    prep.local_range()
    prep.green()
    if cfg.structure_check:
        prep.blurred_small()
        prep.textured(cfg.structure_texture)
    return prep


def check_image(img, name: str) -> np.ndarray:
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(name, f"must be an HxWx3 RGB image, got shape {getattr(img, 'shape', None)}")
    if img.dtype != np.uint8:
        raise InputError(name, f"must be uint8, got {img.dtype}")
    if min(img.shape[:2]) < 16:
        raise InputError(name, f"is too small ({img.shape[1]}x{img.shape[0]})")
    return img[..., :3]
