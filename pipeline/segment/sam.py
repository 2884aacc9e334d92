"""`sam`: SAM 3 / SAM 2 in-process through transformers (the `gpu` extra: torch + transformers).

`SamEngine` owns one loaded checkpoint and its pre- and post-processing; `scripts/serve_sam.py`
serves the same engine over HTTP for `sam-http`. Families, told apart by the checkpoint's
config.model_type:

* `sam3` (facebook/sam3): names through `Sam3Model` (open-vocabulary detection + masks, the
  paper's SAM 3), clicks and boxes through `Sam3TrackerModel` (SAM 2-style prompting), both from
  the same checkpoint;
* `sam3_tracker`, `sam2` (facebook/sam2.1-hiera-*): clicks and boxes only.

Pre-/post-processing is done here with numpy + torch (resize to the model's square input,
the checkpoint's mean/std from its preprocessor_config.json, prompts scaled onto that grid; low-res
mask logits upsampled to the input image, threshold 0) rather than by transformers' image
processors, which need torchvision: one dependency less and one code path on CPU and GPU.
Weights come from a local directory or the local Hugging Face cache; nothing is downloaded when
HF_HUB_OFFLINE=1.
"""
from __future__ import annotations

import asyncio
import json
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..errors import InputError, Status
from ..geometry import RGBDFrame
from .base import SegmentationResult, SegmentPrompt, failure

DEFAULT_MODEL = "facebook/sam3"
_FAMILY_DEFAULTS = {   # (input side, mean, std) when the checkpoint has no preprocessor_config.json
    "sam3": (1008, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
    "sam3_tracker": (1008, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
    "sam2": (1024, (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)),
}


@dataclass
class EngineOutput:
    status: Status
    mask: np.ndarray | None        # HxW bool on the input image
    score: float | None
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


class SamEngine:
    """A loaded SAM checkpoint: image (uint8 RGB) + points/box/text -> mask on the image's grid."""

    def __init__(self, family: str, model_id: str, device: str, point_model: Any = None, text_model: Any = None,
                 tokenizer: Any = None, side: int = 1024, mean=(0.5,) * 3, std=(0.5,) * 3, dtype: Any = None):
        self.family, self.model_id, self.device = family, model_id, device
        self.point_model, self.text_model, self.tokenizer = point_model, text_model, tokenizer
        self.side, self.mean, self.std = int(side), np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.dtype = dtype
        self.lock = threading.Lock()   # one forward pass at a time per engine (GPU memory)

    # -- loading
    @classmethod
    def load(cls, model_id: str = DEFAULT_MODEL, device: str | None = None, dtype: str | None = None,
             prompts: tuple[str, ...] = ("points", "text")) -> "SamEngine":
        """prompts: which models to load from a SAM 3 checkpoint ("points": the tracker for clicks
        and boxes, "text": the detector for names); SAM 2 has the first only."""
        import torch
        import transformers as tf
        device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        tdtype = {"float32": torch.float32, "float16": torch.float16, "bfloat16": torch.bfloat16,
                  None: torch.float32 if device == "cpu" else torch.bfloat16}[dtype]
        cfg = tf.AutoConfig.from_pretrained(model_id)
        family = cfg.model_type
        if family not in _FAMILY_DEFAULTS:
            raise InputError("sam.model", f"{model_id} is a {family!r} checkpoint; expected sam3, sam3_tracker or sam2")
        side, mean, std = _preprocessor_settings(model_id, family)
        kw = {"dtype": tdtype}
        point_model = text_model = tokenizer = None
        if family == "sam2":
            point_model = tf.Sam2Model.from_pretrained(model_id, **kw)
        else:
            if "points" in prompts:
                point_model = tf.Sam3TrackerModel.from_pretrained(model_id, **kw)
            if family == "sam3" and "text" in prompts:
                text_model = tf.Sam3Model.from_pretrained(model_id, **kw)
                tokenizer = tf.AutoTokenizer.from_pretrained(model_id)
        for m in (point_model, text_model):
            if m is not None:
                m.to(device).eval()
        return cls(family, model_id, device, point_model, text_model, tokenizer, side, mean, std, tdtype)

    @property
    def understands_text(self) -> bool:
        return self.text_model is not None

    # -- processing
    def preprocess(self, image_rgb: np.ndarray):
        """uint8 HxWx3 -> (1, 3, side, side) float tensor: resize (no aspect kept, as SAM 2/3 train), /255, mean/std."""
        import cv2
        import torch
        x = cv2.resize(image_rgb, (self.side, self.side), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
        x = (x - self.mean) / self.std
        t = torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]
        return t.to(self.device, self.dtype or torch.float32)

    def scale_xy(self, xy: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        """Pixel coordinates on the input image -> on the model's square grid."""
        H, W = hw
        return np.asarray(xy, np.float32) * np.array([self.side / W, self.side / H], np.float32)

    @staticmethod
    def postprocess(logits, hw: tuple[int, int]) -> np.ndarray:
        """Low-res mask logits (..., h, w) -> bool masks (..., H, W) on the input image (bilinear, > 0)."""
        import torch
        import torch.nn.functional as F
        t = logits if isinstance(logits, torch.Tensor) else torch.as_tensor(logits)
        shape = t.shape
        t = t.reshape(-1, 1, shape[-2], shape[-1]).float()
        up = F.interpolate(t, size=hw, mode="bilinear", align_corners=False)
        return (up > 0).reshape(*shape[:-2], *hw).cpu().numpy()

    def predict(self, image_rgb: np.ndarray, points=(), labels=None, box=None, text: str | None = None,
                text_threshold: float = 0.4) -> EngineOutput:
        import torch
        hw = image_rgb.shape[:2]
        with self.lock, torch.inference_mode():
            if points or box is not None:
                if self.point_model is None:
                    return EngineOutput(Status.BAD_PROMPT, None, None, f"{self.model_id} is loaded for names only; "
                                        "give the object's name, or load it with clicks and boxes")
                return self._predict_points(image_rgb, hw, list(points), labels, box)
            if text:
                if not self.understands_text:
                    return EngineOutput(Status.BAD_PROMPT, None, None,
                                        f"{self.model_id} ({self.family}) does not segment by name; use a SAM 3 "
                                        "checkpoint (facebook/sam3) or give a click or a box")
                return self._predict_text(image_rgb, hw, text, text_threshold)
        return EngineOutput(Status.BAD_PROMPT, None, None, "no prompt: give points, a box or a text")

    def _predict_points(self, image_rgb, hw, points, labels, box) -> EngineOutput:
        import torch
        kw: dict[str, Any] = {"pixel_values": self.preprocess(image_rgb)}
        if points:
            p = self.scale_xy(np.asarray(points, np.float32), hw)
            lab = np.ones(len(points), np.int64) if labels is None else np.asarray(labels, np.int64)
            kw["input_points"] = torch.from_numpy(p)[None, None].to(self.device, self.dtype)
            kw["input_labels"] = torch.from_numpy(lab)[None, None].to(self.device)
        if box is not None:
            b = self.scale_xy(np.asarray(box, np.float32).reshape(2, 2), hw).reshape(4)
            kw["input_boxes"] = torch.from_numpy(b)[None, None].to(self.device, self.dtype)
        # one click is ambiguous (part / object / group): ask for 3 masks and keep the best-scored
        multi = box is None and len(points) == 1
        out = self.point_model(**kw, multimask_output=multi)
        iou = out.iou_scores[0, 0].float().cpu().numpy()          # (num_masks,)
        masks = self.postprocess(out.pred_masks[0, 0], hw)        # (num_masks, H, W)
        i = int(np.argmax(iou))
        m = masks[i]
        extra = {"iou_scores": [round(float(x), 4) for x in iou], "chosen": i}
        if not m.any():
            return EngineOutput(Status.NO_OBJECT, None, float(iou[i]), "the model found no object at the prompt", extra)
        return EngineOutput(Status.OK, m, float(np.clip(iou[i], 0, 1)), "", extra)

    def _predict_text(self, image_rgb, hw, text, threshold) -> EngineOutput:
        import torch
        tok = self.tokenizer([text], padding="max_length", max_length=32, truncation=True, return_tensors="pt")
        out = self.text_model(pixel_values=self.preprocess(image_rgb), input_ids=tok["input_ids"].to(self.device),
                              attention_mask=tok["attention_mask"].to(self.device))
        scores = torch.sigmoid(out.pred_logits[0].float())
        if getattr(out, "presence_logits", None) is not None:
            scores = scores * torch.sigmoid(out.presence_logits[0].float()).reshape(-1)[:1]
        scores = scores.cpu().numpy().reshape(-1)
        keep = np.nonzero(scores >= threshold)[0]
        extra = {"n_detections": int(len(keep)), "top_scores": [round(float(s), 4) for s in np.sort(scores)[::-1][:5]]}
        if len(keep) == 0:
            return EngineOutput(Status.NO_OBJECT, None, float(scores.max()) if len(scores) else None,
                                f"no {text!r} found in the object view (best score {scores.max():.2f} < {threshold}); "
                                "click on it or drag a box around it", extra)
        order = keep[np.argsort(scores[keep])[::-1]]
        masks = self.postprocess(out.pred_masks[0][torch.as_tensor(order[:2])], hw)
        if len(order) > 1:
            a, b = masks[0], masks[1]
            overlap = (a & b).sum() / max(1, min(a.sum(), b.sum()))
            if overlap < 0.5 and scores[order[1]] > 0.8 * scores[order[0]]:
                return EngineOutput(Status.AMBIGUOUS_OBJECT, None, float(scores[order[0]]),
                                    f"{len(order)} objects match {text!r} about equally; click on the one you mean", extra)
        if not masks[0].any():
            return EngineOutput(Status.NO_OBJECT, None, float(scores[order[0]]), f"{text!r}: the mask is empty", extra)
        return EngineOutput(Status.OK, masks[0], float(scores[order[0]]), "", extra)


def _preprocessor_settings(model_id: str, family: str) -> tuple[int, tuple, tuple]:
    side, mean, std = _FAMILY_DEFAULTS[family]
    doc = None
    p = Path(model_id) / "preprocessor_config.json"
    if p.is_file():
        doc = json.loads(p.read_text())
    else:
        try:
            from huggingface_hub import hf_hub_download
            doc = json.loads(Path(hf_hub_download(model_id, "preprocessor_config.json")).read_text())
        except Exception:   # no such file in the repo or offline without it: the family's defaults
            doc = None
    if doc:
        d = doc.get("image_processor", doc)
        size = d.get("size") or {}
        side = int(size.get("height") or size.get("longest_edge") or side)
        mean = tuple(d.get("image_mean") or mean)
        std = tuple(d.get("image_std") or std)
    return side, mean, std


# ---------------------------------------------------------------------------------------------
_ENGINES: dict[tuple, SamEngine] = {}
_ENGINES_LOCK = threading.Lock()


def get_engine(model_id: str, device: str | None = None, dtype: str | None = None) -> SamEngine:
    key = (model_id, device, dtype)
    with _ENGINES_LOCK:
        if key not in _ENGINES:
            _ENGINES[key] = SamEngine.load(model_id, device, dtype)
        return _ENGINES[key]


def check_prompt_on_frame(prompt: SegmentPrompt, w: int, h: int) -> str | None:
    for (u, v) in prompt.points:
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            return f"the click at ({u:g}, {v:g}) lies outside the {w}x{h} image; click on the object inside the picture"
    if prompt.box is not None:
        x0, y0, x1, y1 = prompt.box
        if min(x1, w) - max(x0, 0) < 3 or min(y1, h) - max(y0, 0) < 3:
            return f"the box ({x0:g},{y0:g})-({x1:g},{y1:g}) has no area inside the {w}x{h} image; drag a box around the object"
    return None


def clip_box(box, w: int, h: int):
    x0, y0, x1, y1 = box
    return (max(0.0, x0), max(0.0, y0), min(w - 1.0, x1), min(h - 1.0, y1))


class SamSegmenter:
    """In-process SAM. Config: model (a HF id or a local directory; $AERMANI_SAM_MODEL, default
    facebook/sam3), device ($AERMANI_SAM_DEVICE; cuda when available), dtype, text_threshold."""

    name: ClassVar[str] = "sam"

    def __init__(self, model: str | None = None, device: str | None = None, dtype: str | None = None,
                 text_threshold: float | str = 0.4, engine: SamEngine | None = None):
        self.model = model or os.environ.get("AERMANI_SAM_MODEL") or DEFAULT_MODEL
        self.device = device or os.environ.get("AERMANI_SAM_DEVICE") or None
        self.dtype = dtype
        self.text_threshold = float(text_threshold)
        self._engine = engine

    def engine(self) -> SamEngine:
        if self._engine is None:
            self._engine = get_engine(self.model, self.device, self.dtype)
        return self._engine

    async def segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult:
        return await asyncio.to_thread(self._segment, frame, prompt)

    def _segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult:
        t0 = time.perf_counter()
        bad = check_prompt_on_frame(prompt, frame.width, frame.height)
        if bad:
            return failure(self.name, Status.BAD_PROMPT, bad)
        try:
            eng = self.engine()
        except ImportError as e:
            return failure(self.name, Status.SEGMENTER_ERROR, f"sam needs torch and transformers: pip install -e '.[gpu]' ({e})")
        except InputError as e:
            return failure(self.name, Status.SEGMENTER_ERROR, str(e))
        except Exception as e:   # weights missing offline, wrong directory, out of memory...
            return failure(self.name, Status.SEGMENTER_ERROR,
                           f"could not load {self.model}: {type(e).__name__}: {str(e)[:300]} (weights must be in a local "
                           "directory or the local Hugging Face cache; set AERMANI_SAM_MODEL, or use sam-http)")
        t1 = time.perf_counter()
        box = clip_box(prompt.box, frame.width, frame.height) if prompt.box is not None else None
        try:
            out = eng.predict(frame.color, prompt.points, None, box, prompt.text, self.text_threshold)
        except Exception as e:
            return failure(self.name, Status.SEGMENTER_ERROR, f"{self.model} failed: {type(e).__name__}: {str(e)[:300]}")
        t2 = time.perf_counter()
        ev = {"model": eng.model_id, "family": eng.family, "device": str(eng.device), **out.extra}
        msg = out.message or f"object segmented by {eng.family}: {int(out.mask.sum())} px"
        return SegmentationResult(mask=out.mask, status=out.status, backend=self.name, message=msg, score=out.score,
                                  evidence=ev, timings_ms={"load": (t1 - t0) * 1e3, "model": (t2 - t1) * 1e3,
                                                           "total": (t2 - t0) * 1e3})
