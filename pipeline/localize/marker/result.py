"""What detection found (`MarkerDetection`): the outcome and its evidence - masks, blobs, the
change map, the registration - and the summary the benchmark, the API and the UI read."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import Status
from ..registration import Registration


@dataclass
class MarkerDetection:
    status: Status
    pixel: tuple[float, float] | None
    message: str
    blobs: list[dict[str, Any]] = field(default_factory=list)
    changed_frac: float = 0.0
    regions: list[dict[str, Any]] = field(default_factory=list)
    warp: np.ndarray | None = None          # 2x3, input grid -> resized edited grid
    registered: np.ndarray | None = None    # edited image on the input grid
    marker_mask: np.ndarray | None = None
    change_mask: np.ndarray | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    registration: Registration | None = None
    covered_mask: np.ndarray | None = None  # input pixels the edit shows (bool, input grid)
    margin_blobs: list[dict[str, Any]] = field(default_factory=list)  # dots where the edit shows no input (input-grid px)

    def summary(self) -> dict[str, Any]:
        reg = self.registration
        return {"status": str(self.status), "pixel": None if self.pixel is None else [round(self.pixel[0], 2), round(self.pixel[1], 2)],
                "message": self.message, "blobs": self.blobs, "changed_frac": round(self.changed_frac, 5),
                "regions": self.regions, "warp": None if self.warp is None else np.round(self.warp, 5).tolist(),
                "registration": None if reg is None else reg.summary(),
                "registration_kind": None if reg is None else reg.kind,
                "registration_residual": None if reg is None or not np.isfinite(reg.residual) else round(float(reg.residual), 4),
                "coverage": None if reg is None else round(float(reg.coverage), 4),
                "margin_blobs": self.margin_blobs}


def public_blob(b: dict) -> dict:
    """A dot as reported: its pixel, area and score, rounded."""
    return {"pixel": [round(b["pixel"][0], 2), round(b["pixel"][1], 2)], "area_px": int(b["area_px"]),
            "score": round(float(b.get("score", 0.0)), 1)}
