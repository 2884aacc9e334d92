"""The Segmenter interface, its prompt and result types, and the backend registry.

A segmenter turns the held object's RGB-D view plus a prompt (pixels, a box, the object's name, or
several of them) into a binary mask M_O on that view's image grid. Same style as the localizers
(pipeline/localize/base.py): backends are chosen by name, heavy imports happen on first use, and
`segment` is async so HTTP backends never block the event loop. A segmentation failure is a
status with an actionable message, never an exception; a malformed prompt is an InputError.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from .. import registry
from ..errors import InputError, Status
from ..geometry import RGBDFrame


def _finite_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and bool(np.isfinite(x))


@dataclass
class SegmentPrompt:
    """What the user says the object is. points: (u, v) pixels on the object (u right, v down);
    box: (x0, y0, x1, y1) pixels around it; text: its name ("the red mug")."""

    points: list[tuple[float, float]] = field(default_factory=list)
    box: tuple[float, float, float, float] | None = None
    text: str | None = None

    def __post_init__(self) -> None:
        pts = []
        for i, p in enumerate(self.points or []):
            if not isinstance(p, (list, tuple, np.ndarray)) or len(p) != 2 or not all(_finite_number(x) for x in p):
                raise InputError(f"prompt.points[{i}]", f"must be (u, v) pixel coordinates, got {p!r}")
            pts.append((float(p[0]), float(p[1])))
        self.points = pts
        if self.box is not None:
            b = self.box
            if not isinstance(b, (list, tuple, np.ndarray)) or len(b) != 4 or not all(_finite_number(x) for x in b):
                raise InputError("prompt.box", f"must be (x0, y0, x1, y1) pixel coordinates, got {b!r}")
            x0, y0, x1, y1 = (float(x) for x in b)
            if x1 <= x0 or y1 <= y0:
                raise InputError("prompt.box", f"is empty ({x0:g},{y0:g})-({x1:g},{y1:g}): x1 must exceed x0 and "
                                               "y1 must exceed y0; drag a box around the object")
            self.box = (x0, y0, x1, y1)
        if self.text is not None:
            if not isinstance(self.text, str):
                raise InputError("prompt.text", f"must be a string, got {type(self.text).__name__}")
            self.text = self.text.strip() or None
        if not self.points and self.box is None and self.text is None:
            raise InputError("prompt", "needs at least one of points (a click on the object), box or text (its name)")

    @property
    def kind(self) -> str:
        return "+".join(k for k, v in (("points", self.points), ("box", self.box), ("text", self.text)) if v)

    def to_json(self) -> dict[str, Any]:
        return {"points": [[round(u, 2), round(v, 2)] for u, v in self.points],
                "box": None if self.box is None else [round(x, 2) for x in self.box], "text": self.text}

    @classmethod
    def from_json(cls, d: Any, field_name: str = "prompt") -> "SegmentPrompt":
        if not isinstance(d, dict):
            raise InputError(field_name, f"must be an object with points, box or text; got {type(d).__name__}")
        unknown = set(d) - {"points", "box", "text"}
        if unknown:
            raise InputError(field_name, f"unknown key(s) {sorted(unknown)}; expected points, box, text")
        pts = d.get("points") or []
        if not isinstance(pts, list):
            raise InputError(f"{field_name}.points", "must be a list of [u, v]")
        try:
            return cls(points=[tuple(p) if isinstance(p, list) else p for p in pts], box=d.get("box"), text=d.get("text"))
        except InputError as e:
            raise InputError(e.field.replace("prompt", field_name, 1), e.problem) from None


@dataclass
class SegmentationResult:
    """mask: HxW bool on the frame's grid (None when the status is a failure). score: the backend's
    confidence in 0..1 where it has one. evidence: backend-specific (arrays stay here for the
    console; `to_json` keeps only what serialises)."""

    mask: np.ndarray | None
    status: Status
    backend: str
    message: str = ""
    score: float | None = None
    evidence: dict[str, Any] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == Status.OK and self.mask is not None and bool(self.mask.any())

    def to_json(self) -> dict[str, Any]:
        from ..localize.base import _jsonable
        m = self.mask
        info: dict[str, Any] = {"status": str(self.status), "backend": self.backend, "message": self.message,
                                "score": None if self.score is None else round(float(self.score), 4),
                                "timings_ms": {k: round(float(v), 2) for k, v in self.timings_ms.items()},
                                "evidence": _jsonable(self.evidence)}
        if m is not None and m.any():
            vv, uu = np.nonzero(m)
            info["mask_area_px"] = int(m.sum())
            info["mask_bbox"] = [int(uu.min()), int(vv.min()), int(uu.max()) + 1, int(vv.max()) + 1]
        else:
            info["mask_area_px"] = 0
            info["mask_bbox"] = None
        return info


def failure(backend: str, status: Status, message: str, **evidence: Any) -> SegmentationResult:
    return SegmentationResult(mask=None, status=status, backend=backend, message=message, evidence=dict(evidence))


@runtime_checkable
class Segmenter(Protocol):
    """RGB-D frame + prompt -> SegmentationResult on that frame's grid."""

    name: str

    async def segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult: ...


_SEG = "segmenter"
for _name, _target, _config, _desc, _passthrough in (
        ("tabletop", "pipeline.segment.tabletop:TabletopSegmenter", "pipeline.segment.tabletop:TabletopConfig",
         "geometric: support plane, clusters above it, GrabCut (CPU)", ()),
        ("sam-http", "pipeline.segment.sam_http:SamHttpSegmenter", "pipeline.segment.options:SamHttpOptions",
         "a client of scripts/serve_sam.py (SAM 3 on a GPU machine)", ()),
        ("sam", "pipeline.segment.sam:SamSegmenter", "pipeline.segment.options:SamOptions",
         "SAM 3 / SAM 2 in-process through transformers", ("engine",))):
    registry.register(registry.Backend(_SEG, _name, _target, _config, _desc, passthrough=_passthrough))
DEFAULT_SEGMENTER = "tabletop"


def register_segmenter(name: str, factory: str | Callable[..., Segmenter], config: str | type | None = None,
                       description: str = "") -> None:
    """Register a backend factory (a callable, or 'module:attr' imported on first use); without a
    config class its factory gets whatever options it is given."""
    registry.register(registry.Backend(_SEG, name, factory, config or registry.AnyOptions, description))


def available_segmenters() -> list[str]:
    return registry.names(_SEG)


def get_segmenter(name: str, **config: Any) -> Segmenter:
    """The backend, its options validated by its config class (InputError naming a bad one)."""
    return registry.create(_SEG, name, **config)


def segmenter_configured(name: str) -> tuple[bool, str]:
    """(usable here?, why not). Cheap: checks imports and settings, loads no model."""
    if name not in available_segmenters():
        return False, f"unknown backend {name!r}; available: {', '.join(available_segmenters())}"
    if name == "tabletop":
        return True, ""
    if name == "sam-http":
        url = os.environ.get("AERMANI_SAM_URL", "").strip()
        if not url:
            return False, "sam-http needs AERMANI_SAM_URL (the base URL of scripts/serve_sam.py, e.g. http://gpu-box:8766)"
        return True, ""
    if name == "sam":
        import importlib.util
        missing = [m for m in ("torch", "transformers") if importlib.util.find_spec(m) is None]
        if missing:
            return False, (f"sam runs in-process and needs {' and '.join(missing)}: pip install -e '.[gpu]' "
                           "(or use sam-http against scripts/serve_sam.py on a GPU machine)")
        return True, ""
    return True, ""  # registered by someone else: no way to tell without building it


def mask_overlay(color_rgb: np.ndarray, mask: np.ndarray | None, tint_rgb=(255, 40, 200), alpha: float = 0.45,
                 outline_px: int = 2) -> np.ndarray:
    """uint8 RGB picture of the mask over the image: the mask tinted, its outline drawn solid."""
    import cv2
    img = np.ascontiguousarray(color_rgb, dtype=np.uint8).copy()
    if mask is None or not np.any(mask):
        return img
    m = np.asarray(mask, bool)
    if m.shape != img.shape[:2]:
        raise InputError("mask", f"is {m.shape[1]}x{m.shape[0]} but the image is {img.shape[1]}x{img.shape[0]}")
    tint = np.asarray(tint_rgb, np.float32)
    img[m] = np.clip((1 - alpha) * img[m].astype(np.float32) + alpha * tint, 0, 255).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, tuple(int(c) for c in tint_rgb), outline_px, cv2.LINE_AA)
    return img


def draw_prompt(img_rgb: np.ndarray, prompt: SegmentPrompt, color=(40, 255, 255)) -> np.ndarray:
    """The prompt drawn on a picture (a cross per point, the box), for overlays and reports."""
    import cv2
    out = np.ascontiguousarray(img_rgb).copy()
    for u, v in prompt.points:
        cv2.drawMarker(out, (int(round(u)), int(round(v))), color, cv2.MARKER_CROSS, 14, 2)
    if prompt.box is not None:
        x0, y0, x1, y1 = (int(round(x)) for x in prompt.box)
        cv2.rectangle(out, (x0, y0), (x1, y1), color, 2)
    return out


_VERB = r"(?:place|put|set down|set|leave|move|drop off|drop|deposit|take|have|get|bring|position|lay)"
_STOP = r"(?:\s+(?:in|into|on|onto|to|next|between|beside|besides|near|at|inside|under|by|behind|in front|left|right|and|it|closest|nearest|goes|over|atop|upon|within|along)\b|[,.?!;:]|$)"


def object_name_from_instruction(instruction: str) -> str | None:
    """The held object's name in an instruction ("Please put the soda can on the tray" -> "soda can"),
    or None when it cannot be read off. A plain pattern, not a language model: it covers the
    benchmark's templates and phrasings like them."""
    import re
    if not isinstance(instruction, str):
        return None
    s = " ".join(instruction.strip().split())
    pats = [rf"\b{_VERB}\s+(?:the|this|that|a|an|my|our)\s+(.+?){_STOP}",
            rf"^(?:the|this)\s+(.+?)\s+goes\b", rf"\b(?:like|want)\s+the\s+(.+?){_STOP}",
            rf"^{_VERB}\s+(.+?){_STOP}"]
    for p in pats:
        m = re.search(p, s, flags=re.IGNORECASE)
        if m:
            name = m.group(1).strip()
            if name and len(name.split()) <= 5:
                return name.lower()
    return None
