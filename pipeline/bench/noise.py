"""Depth-noise model of a passive stereo camera like the ZED 2i, applied to rendered depth.

Stereo depth comes from disparity d = f*B/z, so a disparity error sigma_d gives a depth error
sigma_z ~= z^2 * sigma_d / (f * B): it grows with distance squared. The model works in
disparity space with the *physical* camera's focal length and baseline (not the rendered
image's), then adds what stereo matching does at the image level:

* white per-pixel disparity noise (sub-pixel matching) plus a spatially correlated component
  (matching windows make neighbouring errors alike, so averaging a window does not remove it);
* holes: dark pixels (too little texture/signal), specular highlights on parts tagged
  `specular`, depth discontinuities (occlusion boundaries), and a small random dropout;
* flying pixels: at a discontinuity, some pixels get a depth between foreground and background
  (mixed pixels) instead of either;
* range limits (too near / too far -> no reading).

All parameters are explicit fields of `StereoNoiseModel`. The defaults are stated assumptions
for a ZED 2i, not measurements: 120 mm baseline (spec), matching at the rendered resolution
(HD720, 4 mm lens: fx ~ 881 px), 0.08 px white + 0.04 px correlated disparity noise, which gives
sigma_z ~ 0.85 mm at 1 m and ~ 5.3 mm at 2.5 m (the spec's "< 1 % up to 3 m" is an upper bound).
`StereoNoiseModel.none()` disables every effect.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class StereoNoiseModel:
    baseline_m: float = 0.12             # ZED 2i stereo baseline (spec: 12 cm)
    focal_px: float | None = None        # matching focal length in px; None = the rendered image's fx
    disparity_sigma_px: float = 0.08     # white sub-pixel matching noise (1 sigma)
    correlated_sigma_px: float = 0.04    # spatially correlated disparity error (1 sigma)
    correlated_cell_px: int = 24         # its correlation length on the rendered image
    min_depth_m: float = 0.3             # ZED 2i minimum range (spec 0.3 m)
    max_depth_m: float = 20.0            # ZED 2i maximum range (spec 20 m)
    dark_luma: float = 0.07              # pixels darker than this (0..1 luminance) ...
    dark_dropout: float = 0.6            # ... lose their reading with this probability
    specular_dropout: float = 0.7        # highlight pixels on parts tagged `specular`
    specular_cos: float = 0.97           # |n . h| above this counts as a highlight
    edge_jump_m: float = 0.04            # 3x3 depth range above this (+ edge_jump_rel*z) = discontinuity
    edge_jump_rel: float = 0.02
    edge_dropout: float = 0.35           # discontinuity pixels with no reading
    flying_prob: float = 0.35            # discontinuity pixels that become mixed (flying) pixels
    random_dropout: float = 0.002        # isolated missing pixels anywhere

    @classmethod
    def none(cls) -> "StereoNoiseModel":
        return cls(disparity_sigma_px=0.0, correlated_sigma_px=0.0, dark_dropout=0.0, specular_dropout=0.0,
                   edge_dropout=0.0, flying_prob=0.0, random_dropout=0.0, min_depth_m=0.0, max_depth_m=1e9)

    def to_dict(self) -> dict:
        return asdict(self)

    def sigma_z_m(self, z_m: float | np.ndarray, focal_px: float | None = None) -> float | np.ndarray:
        """1-sigma depth error from disparity noise (white + correlated) at depth z."""
        sd = np.hypot(self.disparity_sigma_px, self.correlated_sigma_px)
        f = self.focal_px or focal_px
        if f is None:
            raise ValueError("focal_px is needed (the model has none)")
        return np.asarray(z_m, float) ** 2 * sd / (f * self.baseline_m)

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator, focal_px: float | None = None, color: np.ndarray | None = None,
              specular_mask: np.ndarray | None = None, normal_world: np.ndarray | None = None,
              view_dir_world: np.ndarray | None = None, light_dir: np.ndarray | None = None) -> np.ndarray:
        """Noisy copy of a clean z-depth image (0 = no hit). Returns float32, 0 = no reading."""
        z = depth_m.astype(np.float64)
        h, w = z.shape
        valid = z > 0
        f = self.focal_px or focal_px
        if f is None:
            raise ValueError("focal_px is needed: pass the image's fx or set StereoNoiseModel.focal_px")
        fb = f * self.baseline_m
        disp = np.where(valid, fb / np.where(valid, z, 1.0), 0.0)
        if self.disparity_sigma_px > 0:
            disp = disp + rng.normal(0.0, self.disparity_sigma_px, z.shape)
        if self.correlated_sigma_px > 0:
            gh, gw = max(2, h // self.correlated_cell_px + 2), max(2, w // self.correlated_cell_px + 2)
            coarse = rng.normal(0.0, self.correlated_sigma_px, (gh, gw)).astype(np.float32)
            disp = disp + cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(valid & (disp > 1e-6), fb / disp, 0.0)

        # discontinuities: flying (mixed) pixels and edge holes
        zc = np.where(valid, z, 0.0).astype(np.float32)
        far = np.where(valid, z, 1e4).astype(np.float32)           # background-ish for no-hit pixels
        k = np.ones((3, 3), np.uint8)
        z_hi = cv2.dilate(far, k).astype(np.float64)
        z_lo = cv2.erode(np.where(valid, zc, 1e4).astype(np.float32), k).astype(np.float64)
        edge = valid & ((z_hi - z_lo) > self.edge_jump_m + self.edge_jump_rel * z)
        if edge.any() and (self.flying_prob > 0 or self.edge_dropout > 0):
            r = rng.random(z.shape)
            fly = edge & (r < self.flying_prob) & (z_hi < 1e3)
            t = rng.uniform(0.15, 0.85, z.shape)
            mixed = z_lo + t * (np.minimum(z_hi, 1e3) - z_lo)
            out = np.where(fly, mixed * out / np.where(valid, z, 1.0), out)  # keep the white noise ratio
            drop_edge = edge & ~fly & (r < self.flying_prob + self.edge_dropout)
            out[drop_edge] = 0.0

        drop = np.zeros(z.shape, bool)
        if color is not None and self.dark_dropout > 0:
            luma = (0.299 * color[..., 0] + 0.587 * color[..., 1] + 0.114 * color[..., 2]) / 255.0
            drop |= (luma < self.dark_luma) & (rng.random(z.shape) < self.dark_dropout)
        if specular_mask is not None and specular_mask.any() and self.specular_dropout > 0:
            hl = specular_mask.copy()
            if normal_world is not None and view_dir_world is not None and light_dir is not None:
                v = -view_dir_world / np.linalg.norm(view_dir_world, axis=-1, keepdims=True)
                hv = v + np.asarray(light_dir, float)
                hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
                hl &= np.abs((normal_world * hv).sum(-1)) > self.specular_cos
            drop |= hl & (rng.random(z.shape) < self.specular_dropout)
        if self.random_dropout > 0:
            drop |= rng.random(z.shape) < self.random_dropout
        out[drop] = 0.0
        out[(out < self.min_depth_m) | (out > self.max_depth_m)] = 0.0
        return out.astype(np.float32)


@dataclass(frozen=True)
class StructuredLightNoiseModel:
    """Depth-noise model of a structured-light camera like the Kinect v1 / PrimeSense (the real
    frames of ../shared/data/rgbd-real; docs/scene-model.md): the holes a real sensor leaves that the
    stereo model does not, so the synthetic benchmark meets them too (issue #21).

    * disparity noise and 1/8-px disparity steps at the sensor's own focal length and baseline
      (7.5 cm, ~580 px at VGA): sigma_z ~ 2 mm at 1 m, depth steps ~1.5 cm at 2.3 m;
    * the projector's shadow: the projector sits baseline_m beside the IR camera (+x), so a band
      beside each near object's -x edge, f*B*(1/z_near - 1/z_far) px wide on the rendered image,
      gets no pattern and no reading - the thin holes along depth edges of the real frames;
    * dark (IR-absorbing) and specular surfaces, edge dropouts and flying pixels, random dropouts
      and the range limits, as in StereoNoiseModel.
    Values are stated assumptions from the sensor's published geometry, not a calibration."""
    baseline_m: float = 0.075
    focal_px: float = 580.0              # the IR camera's focal length (VGA)
    disparity_sigma_px: float = 0.07     # sub-pixel matching noise (1 sigma) before quantisation
    disparity_step_px: float = 0.125     # the sensor reports disparity in 1/8 px
    shadow_tol_px: float = 0.5           # projector columns may step back this much (noise) and stay lit
    min_depth_m: float = 0.5
    max_depth_m: float = 4.5
    dark_luma: float = 0.05
    dark_dropout: float = 0.6
    specular_dropout: float = 0.8
    specular_cos: float = 0.97
    edge_jump_m: float = 0.04
    edge_jump_rel: float = 0.02
    edge_dropout: float = 0.3
    flying_prob: float = 0.2
    random_dropout: float = 0.002

    def to_dict(self) -> dict:
        return {"kind": "structured_light", **asdict(self)}

    def sigma_z_m(self, z_m, focal_px: float | None = None):
        return np.asarray(z_m, float) ** 2 * self.disparity_sigma_px / (self.focal_px * self.baseline_m)

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator, focal_px: float | None = None, color=None,
              specular_mask=None, normal_world=None, view_dir_world=None, light_dir=None) -> np.ndarray:
        """Noisy copy of a clean z-depth image (0 = no hit); focal_px: the rendered image's fx (the
        projector's shadow is geometry on that image). Returns float32, 0 = no reading."""
        if focal_px is None:
            raise ValueError("focal_px (the rendered image's fx) is needed for the projector's shadow")
        z = depth_m.astype(np.float64)
        valid = z > 0
        fb = self.focal_px * self.baseline_m
        disp = np.where(valid, fb / np.where(valid, z, 1.0), 0.0)
        if self.disparity_sigma_px > 0:
            disp = disp + rng.normal(0.0, self.disparity_sigma_px, z.shape)
        if self.disparity_step_px > 0:
            disp = np.round(disp / self.disparity_step_px) * self.disparity_step_px
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(valid & (disp > 1e-6), fb / disp, 0.0)
        out[valid & _projector_shadow(z, valid, focal_px * self.baseline_m, self.shadow_tol_px)] = 0.0
        # the stereo model's image-level effects, with this sensor's parameters and no disparity noise
        rest = StereoNoiseModel(disparity_sigma_px=0.0, correlated_sigma_px=0.0, min_depth_m=self.min_depth_m,
                                max_depth_m=self.max_depth_m, dark_luma=self.dark_luma, dark_dropout=self.dark_dropout,
                                specular_dropout=self.specular_dropout, specular_cos=self.specular_cos,
                                edge_jump_m=self.edge_jump_m, edge_jump_rel=self.edge_jump_rel,
                                edge_dropout=self.edge_dropout, flying_prob=self.flying_prob,
                                random_dropout=self.random_dropout)
        keep = out > 0
        holes = rest.apply(np.where(keep, z, 0.0), rng, focal_px=focal_px, color=color, specular_mask=specular_mask,
                           normal_world=normal_world, view_dir_world=view_dir_world, light_dir=light_dir)
        # where the image-level pass made a flying pixel it returns a mixed depth; keep those, else ours
        return np.where(holes > 0, np.where(np.abs(holes - z) > 1e-9, holes, out), 0.0).astype(np.float32)


def _projector_shadow(z: np.ndarray, valid: np.ndarray, fb_px_m: float, tol_px: float) -> np.ndarray:
    """Pixels the projector (fb_px_m / z px to +x of the camera's view of each point) cannot light:
    along each row a point is lit when its projector column is not beyond that of any point to its
    +x side (a nearer surface there stands between it and the projector)."""
    h, w = z.shape
    u = np.arange(w, dtype=np.float64)[None, :]
    up = np.where(valid, u - fb_px_m / np.where(valid, z, 1.0), u)   # no hit: far away, column unchanged
    suffix_min = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
    nxt = np.concatenate([suffix_min[:, 1:], np.full((h, 1), np.inf)], axis=1)
    return up > nxt + tol_px
