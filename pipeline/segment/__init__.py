"""Object masks: segment the held object in its RGB-D view from a click, a box or its name.

Backends by name (`get_segmenter`): `tabletop` (geometric, CPU, default), `sam-http` (a client of
scripts/serve_sam.py), `sam` (SAM 3 / SAM 2 in-process through transformers)."""
from .base import (DEFAULT_SEGMENTER, SegmentationResult, Segmenter, SegmentPrompt, available_segmenters,
                   draw_prompt, get_segmenter, mask_overlay, register_segmenter, segmenter_configured)

__all__ = ["DEFAULT_SEGMENTER", "SegmentationResult", "Segmenter", "SegmentPrompt", "available_segmenters",
           "draw_prompt", "get_segmenter", "mask_overlay", "register_segmenter", "segmenter_configured",
           "segment_sync"]


def segment_sync(frame, prompt, backend: str = DEFAULT_SEGMENTER, **config):
    """Blocking convenience for callers without an event loop (CLI, task loading, benchmark)."""
    import asyncio
    seg = get_segmenter(backend, **config)
    return asyncio.run(seg.segment(frame, prompt))
