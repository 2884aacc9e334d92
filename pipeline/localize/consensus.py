"""Consensus over N samples of one backend (beyond the paper).

Sample the backend N times concurrently, cluster the returned pixels, report the consensus
(median of the largest cluster) with agreement = cluster size / N. When the largest cluster holds
less than `min_agreement` of the samples the answer is ambiguous_marker - never a silent pick.
"""
from __future__ import annotations

import asyncio
import time
from collections import Counter
from typing import Any

import numpy as np

from ..errors import InputError, Status
from .base import LocalizationResult, Localizer, get_localizer


def cluster_points(points: np.ndarray | list, radius_px: float) -> list[np.ndarray]:
    """Greedy density clustering: repeatedly take the point with the most neighbours within
    radius_px as a centre and claim those neighbours. Returns index arrays, largest first.

    Deterministic and O(n^2): n is a handful of samples or model points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    left = np.arange(len(pts))
    clusters: list[np.ndarray] = []
    while left.size:
        d = np.linalg.norm(pts[left, None, :] - pts[None, left, :], axis=2)
        counts = (d <= radius_px).sum(axis=1)
        c = int(np.argmax(counts))      # ties: the earliest sample
        members = left[d[c] <= radius_px]
        clusters.append(members)
        left = np.setdiff1d(left, members, assume_unique=True)
    return sorted(clusters, key=len, reverse=True)


def summarise_clusters(pts: np.ndarray, clusters: list[np.ndarray]) -> list[dict[str, Any]]:
    return [{"pixel": [round(float(v), 2) for v in np.median(pts[c], axis=0)], "size": int(len(c)),
             "members": [int(i) for i in c]} for c in clusters]


class ConsensusLocalizer:
    """Wraps any localizer: get_localizer("consensus", backend="gemini", n=5, model=...)."""

    name = "consensus"

    def __init__(self, backend: str | Localizer = "gemini", n: int = 5, radius_px: float | None = None,
                 radius_frac: float = 0.03, min_agreement: float = 0.6,
                 accept: tuple[str, ...] = ("ok",), **backend_config: Any):
        try:  # CLI --config passes strings
            n, radius_frac, min_agreement = int(n), float(radius_frac), float(min_agreement)
            radius_px = None if radius_px in (None, "", "none") else float(radius_px)
        except (TypeError, ValueError):
            raise InputError("consensus", "n must be an integer; radius_px, radius_frac, min_agreement numbers") from None
        if isinstance(accept, str):
            accept = tuple(a.strip() for a in accept.split(",") if a.strip())
        if n < 1 or n > 64:
            raise InputError("consensus.n", f"must be an integer 1..64, got {n!r}")
        if not 0 < min_agreement <= 1:
            raise InputError("consensus.min_agreement", f"must be in (0, 1], got {min_agreement!r}")
        self.inner: Localizer = get_localizer(backend, **backend_config) if isinstance(backend, str) else backend
        self.n = n
        self.radius_px = radius_px
        self.radius_frac = radius_frac
        self.min_agreement = min_agreement
        self.accept = {Status(a) for a in accept}
        self.model_id = getattr(self.inner, "model_id", None)

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        t0 = time.perf_counter()
        h, w = image_rgb.shape[:2]
        radius = self.radius_px if self.radius_px is not None else self.radius_frac * float(np.hypot(w, h))
        results = await asyncio.gather(*(self.inner.localize(image_rgb, instruction, **context) for _ in range(self.n)),
                                       return_exceptions=True)
        samples: list[LocalizationResult] = []
        for r in results:
            if isinstance(r, BaseException):
                if isinstance(r, InputError):   # the caller's mistake: same for every sample
                    raise r
                r = LocalizationResult(None, Status.EDITOR_ERROR, getattr(self.inner, "name", "?"), self.model_id,
                                       f"sample failed: {type(r).__name__}: {r}")
            samples.append(r)
        usable = [i for i, r in enumerate(samples) if r.pixel is not None and r.status in self.accept]
        pts = np.array([samples[i].pixel for i in usable], dtype=np.float64).reshape(-1, 2)
        inner_name = getattr(self.inner, "name", "?")
        evidence: dict[str, Any] = {"samples": [self._sample_summary(r) for r in samples], "radius_px": round(radius, 2),
                                    "n": self.n, "inner_backend": inner_name}
        timings = {"total": (time.perf_counter() - t0) * 1e3}
        backend = f"consensus({inner_name})"

        if not usable:
            counts = Counter(r.status for r in samples)
            status = counts.most_common(1)[0][0]
            msgs = "; ".join(dict.fromkeys(r.message for r in samples if r.message))
            return LocalizationResult(None, status, backend, self.model_id,
                                      f"no usable sample out of {self.n} (statuses: "
                                      + ", ".join(f"{s}x{c}" for s, c in counts.items()) + f"): {msgs[:400]}",
                                      timings, {**evidence, "agreement": 0.0})
        clusters = cluster_points(pts, radius)
        info = summarise_clusters(pts, clusters)
        for c in info:
            c["members"] = [usable[i] for i in c["members"]]   # sample indices
        best = info[0]
        agreement = best["size"] / self.n
        evidence.update(clusters=info, agreement=round(agreement, 3))
        # the sample closest to the consensus carries its edited image (for replay/console)
        centre = np.array(best["pixel"])
        rep = min(best["members"], key=lambda i: float(np.linalg.norm(np.array(samples[i].pixel) - centre)))
        evidence["representative_sample"] = rep
        for k in ("edited_image", "detection", "raw_answer"):
            if k in samples[rep].evidence:
                evidence[k] = samples[rep].evidence[k]
        if agreement < self.min_agreement:
            where = ", ".join(f"({c['pixel'][0]:.0f}, {c['pixel'][1]:.0f}) x{c['size']}" for c in info[:4])
            return LocalizationResult(None, Status.AMBIGUOUS_MARKER, backend, self.model_id,
                                      f"samples disagree: best cluster holds {best['size']}/{self.n} "
                                      f"(< {self.min_agreement:.0%}); clusters at {where}; click the point or retry",
                                      timings, evidence)
        return LocalizationResult((best["pixel"][0], best["pixel"][1]), Status.OK, backend, self.model_id,
                                  f"{best['size']}/{self.n} samples agree within {radius:.0f} px at "
                                  f"({best['pixel'][0]:.1f}, {best['pixel'][1]:.1f})", timings, evidence)

    @staticmethod
    def _sample_summary(r: LocalizationResult) -> dict[str, Any]:
        return {"status": str(r.status), "pixel": None if r.pixel is None else [round(float(r.pixel[0]), 2), round(float(r.pixel[1]), 2)],
                "message": r.message[:200], "total_ms": round(r.timings_ms.get("total", 0.0), 1)}
