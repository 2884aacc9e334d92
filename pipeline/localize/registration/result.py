"""What a registration found (`Registration`): which path registered the edit, its residual, how
much of the input the edit shows, and what was tried on the way."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .keypoints import FEATURES


@dataclass
class Registration:
    kind: str                               # "identity", "resize", "resize+ecc", "orb+ecc", "sift+ecc", "orb"...
    warp: np.ndarray | None                 # 2x3, input grid -> resized grid (None = identity)
    residual: float                         # 1 - ECC correlation at the final warp (nan when not measured)
    coverage: float = 1.0                   # share of the input grid the edit shows
    n_inliers: int | None = None            # feature path only
    fast_residual: float | None = None      # the fast path's residual, when the feature path ran
    ms: float = 0.0
    tried: list[str] = field(default_factory=list)

    @property
    def reframed(self) -> bool:
        return self.kind.split("+")[0] in FEATURES

    def summary(self) -> dict:
        r = lambda v: None if v is None or not np.isfinite(v) else round(float(v), 4)  # noqa: E731
        return {"kind": self.kind, "residual": r(self.residual), "coverage": r(self.coverage),
                "n_inliers": self.n_inliers, "fast_residual": r(self.fast_residual), "ms": round(self.ms, 2),
                "tried": list(self.tried)}
