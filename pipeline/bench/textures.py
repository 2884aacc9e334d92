"""Procedural surface textures for the benchmark scenes (world points -> albedo in 0..1).

Each factory returns a `render.Texture`: a function of world points (N, 3) evaluated in the
surface's own xy frame (origin and rotation given), so a pattern moves with its mat/board.
No texture uses neon green (the marker colour), so a dot stays findable on every pattern.
"""
from __future__ import annotations

import numpy as np

from .render import Texture, checker  # noqa: F401  (checker re-exported for convenience)


def _local_xy(p: np.ndarray, origin, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    x = p[:, 0] - origin[0]
    y = p[:, 1] - origin[1]
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return c * x + s * y, -s * x + c * y


def checker_local(size_m: float, c0, c1, origin=(0.0, 0.0), angle_rad: float = 0.0) -> Texture:
    c0, c1 = np.asarray(c0, float), np.asarray(c1, float)

    def tex(p):
        x, y = _local_xy(p, origin, angle_rad)
        k = (np.floor(x / size_m) + np.floor(y / size_m)).astype(int) % 2
        return np.where(k[:, None] == 0, c0, c1)
    return tex


def stripes(period_m: float, c0, c1, duty: float = 0.5, origin=(0.0, 0.0), angle_rad: float = 0.0) -> Texture:
    c0, c1 = np.asarray(c0, float), np.asarray(c1, float)

    def tex(p):
        x, _ = _local_xy(p, origin, angle_rad)
        k = np.mod(x / period_m, 1.0) < duty
        return np.where(k[:, None], c0, c1)
    return tex


def polka_dots(spacing_m: float, radius_m: float, c_bg, c_dot, origin=(0.0, 0.0)) -> Texture:
    c_bg, c_dot = np.asarray(c_bg, float), np.asarray(c_dot, float)

    def tex(p):
        x, y = _local_xy(p, origin, 0.0)
        gx = np.mod(x, spacing_m) - spacing_m / 2
        gy = np.mod(y, spacing_m) - spacing_m / 2
        k = gx * gx + gy * gy < radius_m * radius_m
        return np.where(k[:, None], c_dot, c_bg)
    return tex


def plaid(period_m: float, c_bg, c_a, c_b, origin=(0.0, 0.0)) -> Texture:
    c_bg, c_a, c_b = (np.asarray(c, float) for c in (c_bg, c_a, c_b))

    def tex(p):
        x, y = _local_xy(p, origin, 0.0)
        a = np.mod(x / period_m, 1.0) < 0.3
        b = np.mod(y / period_m, 1.0) < 0.3
        out = np.tile(c_bg, (len(p), 1))
        out[a] = 0.5 * out[a] + 0.5 * c_a
        out[b] = 0.5 * out[b] + 0.5 * c_b
        return out
    return tex


def _value_noise(x: np.ndarray, y: np.ndarray, scale_m: float, seed: int) -> np.ndarray:
    """Smooth pseudo-random field in [0, 1] (bilinear value noise on a hashed lattice)."""
    gx, gy = x / scale_m, y / scale_m
    ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    fx, fy = gx - ix, gy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)

    def h(a, b):
        v = (a * 374761393 + b * 668265263 + seed * 2147483647) & 0xFFFFFFFF
        v = ((v ^ (v >> 13)) * 1274126177) & 0xFFFFFFFF
        return (v & 0xFFFF) / 65535.0
    v00, v10, v01, v11 = h(ix, iy), h(ix + 1, iy), h(ix, iy + 1), h(ix + 1, iy + 1)
    return (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy


def wood(c_light, c_dark, ring_m: float = 0.012, seed: int = 0, origin=(0.0, 0.0), angle_rad: float = 0.0) -> Texture:
    c_light, c_dark = np.asarray(c_light, float), np.asarray(c_dark, float)

    def tex(p):
        x, y = _local_xy(p, origin, angle_rad)
        n = _value_noise(x, y * 0.15, 0.05, seed)
        t = 0.5 + 0.5 * np.sin((y + 0.04 * n) / ring_m * 2 * np.pi)
        t = t ** 3
        return c_light * (1 - t[:, None]) + c_dark * t[:, None]
    return tex


def marble(c_base, c_vein, seed: int = 0, origin=(0.0, 0.0)) -> Texture:
    c_base, c_vein = np.asarray(c_base, float), np.asarray(c_vein, float)

    def tex(p):
        x, y = _local_xy(p, origin, 0.0)
        n = 0.6 * _value_noise(x, y, 0.06, seed) + 0.4 * _value_noise(x, y, 0.02, seed + 7)
        t = np.abs(np.sin((x + y) * 25 + 8 * n))
        t = np.clip(1 - t, 0, 1) ** 6
        return c_base * (1 - t[:, None]) + c_vein * t[:, None]
    return tex


def speckle(c_base, amount: float = 0.18, scale_m: float = 0.008, seed: int = 0) -> Texture:
    """Fine granite/carpet-like speckle around one colour."""
    c_base = np.asarray(c_base, float)

    def tex(p):
        n = _value_noise(p[:, 0], p[:, 1], scale_m, seed) - 0.5
        return np.clip(c_base[None, :] * (1 + amount * 2 * n[:, None]), 0, 1)
    return tex


# name used in instructions -> factory(rng, origin) for the texture category
def make_named_texture(kind: str, rng: np.random.Generator, origin=(0.0, 0.0)) -> tuple[Texture, str]:
    """A random instance of a named pattern; returns (texture, description for the instruction)."""
    ang = float(rng.uniform(0, np.pi))
    pal = [(0.85, 0.85, 0.82), (0.15, 0.15, 0.18), (0.75, 0.2, 0.2), (0.2, 0.3, 0.75), (0.9, 0.75, 0.2),
           (0.55, 0.35, 0.6), (0.95, 0.55, 0.2)]
    i, j = rng.choice(len(pal), 2, replace=False)
    a, b = pal[i], pal[j]
    seed = int(rng.integers(0, 10_000))
    if kind == "checkered":
        return checker_local(float(rng.uniform(0.025, 0.05)), a, b, origin, ang), "checkered"
    if kind == "striped":
        return stripes(float(rng.uniform(0.02, 0.05)), a, b, 0.5, origin, ang), "striped"
    if kind == "polka":
        return polka_dots(float(rng.uniform(0.03, 0.05)), float(rng.uniform(0.006, 0.01)), a, b, origin), "polka-dot"
    if kind == "plaid":
        return plaid(float(rng.uniform(0.04, 0.07)), a, b, pal[(i + 3) % len(pal)], origin), "plaid"
    if kind == "wood":
        return wood((0.72, 0.52, 0.32), (0.45, 0.28, 0.15), float(rng.uniform(0.008, 0.015)), seed, origin, ang), "wooden"
    if kind == "marble":
        return marble((0.9, 0.9, 0.88), (0.35, 0.35, 0.4), seed, origin), "marble"
    raise ValueError(f"unknown texture kind {kind!r}")


TEXTURE_KINDS = ("checkered", "striped", "polka", "plaid", "wood", "marble")
