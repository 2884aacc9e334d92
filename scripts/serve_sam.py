#!/usr/bin/env python
"""Self-hosted segmentation server for the `sam-http` backend: SAM 3 (or SAM 2) through
transformers, behind a small JSON contract (pipeline/segment/sam_http.py is its client).

    pip install -e '.[gpu]'                                    # torch, transformers
    python scripts/serve_sam.py --model facebook/sam3 --port 8766
    AERMANI_SAM_URL=http://gpu-box:8766 aermani-place segment TASK_DIR --text "soda can" --backend sam-http

    POST /segment  JSON {"image": <base64 PNG/JPEG>, "points": [[u, v], ...], "labels": [1, ...],
                         "box": [x0, y0, x1, y1], "text": str, "params": {"text_threshold": float}}
      -> 200 JSON {"status": "ok" | "no_object" | "ambiguous_object" | "bad_prompt", "message": str,
                   "mask": <base64 8-bit PNG, 255 = object, the image's size> | null, "score": float | null,
                   "model": str, "family": str, "size": [w, h], "timings_ms": {...}, "extra": {...}}
      -> 4xx/5xx JSON {"error": "..."}
    GET /health -> {"ok": true, "model": ..., "family": ..., "text": bool}

One forward pass at a time (the engine's lock), run in a worker thread so the HTTP side stays
responsive. The model is loaded before the server listens; --model may be a local directory.
"""
from __future__ import annotations

import argparse
import asyncio
import base64
import io
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from server.model_http import MAX_REQUEST_BYTES, Refused, decode_image, error, on_refused, read_json  # noqa: E402

ALLOWED_PARAMS = {"text_threshold"}


def _number_list(x: Any, n: int | None) -> bool:
    return (isinstance(x, list) and (n is None or len(x) == n)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x))


def create_app(engine, max_request_bytes: int = MAX_REQUEST_BYTES, api_key: str | None = None):
    import numpy as np
    from PIL import Image
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import JSONResponse, Response
    from starlette.routing import Route

    async def health(request: Request) -> Response:
        return JSONResponse({"ok": True, "model": engine.model_id, "family": engine.family, "text": engine.understands_text})

    async def segment(request: Request) -> Response:
        body = await read_json(request, api_key, max_request_bytes, "{image, points, labels, box, text, params}")
        if not isinstance(body, dict):
            return error(400, "body must be a JSON object")
        points = body.get("points") or []
        if not isinstance(points, list) or not all(_number_list(p, 2) for p in points):
            return error(400, "points must be a list of [u, v]")
        labels = body.get("labels")
        if labels is not None and (not _number_list(labels, len(points)) or any(v not in (0, 1) for v in labels)):
            return error(400, "labels must be one 0/1 per point")
        box = body.get("box")
        if box is not None and (not _number_list(box, 4) or box[2] <= box[0] or box[3] <= box[1]):
            return error(400, "box must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        text = body.get("text")
        if text is not None and (not isinstance(text, str) or not text.strip()):
            return error(400, "text must be a non-empty string")
        if not points and box is None and not text:
            return error(400, "give points, a box or a text")
        params = body.get("params") or {}
        if not isinstance(params, dict) or set(params) - ALLOWED_PARAMS:
            return error(400, f"params may only hold {sorted(ALLOWED_PARAMS)}")
        rgb = np.asarray(decode_image(body.get("image", "")))
        H, W = rgb.shape[:2]
        for (u, v) in points:
            if not (0 <= u <= W - 1 and 0 <= v <= H - 1):
                return error(400, f"point ({u:g}, {v:g}) lies outside the {W}x{H} image")
        if box is not None:
            box = [max(0.0, box[0]), max(0.0, box[1]), min(W - 1.0, box[2]), min(H - 1.0, box[3])]
            if box[2] - box[0] < 2 or box[3] - box[1] < 2:
                return error(400, f"box has no area inside the {W}x{H} image")
        thr = float(params.get("text_threshold", 0.4))
        t0 = time.perf_counter()
        try:
            out = await asyncio.to_thread(engine.predict, rgb, [tuple(p) for p in points], labels, box,
                                          text.strip() if text else None, thr)
        except Exception as e:  # report, keep serving
            return error(500, f"segmentation failed: {type(e).__name__}: {str(e)[:300]}")
        mask_b64 = None
        if out.mask is not None:
            buf = io.BytesIO()
            Image.fromarray(out.mask.astype(np.uint8) * 255, mode="L").save(buf, format="PNG")
            mask_b64 = base64.b64encode(buf.getvalue()).decode("ascii")
        return JSONResponse({"status": str(out.status), "message": out.message, "mask": mask_b64,
                             "score": None if out.score is None else round(float(out.score), 5),
                             "model": engine.model_id, "family": engine.family, "size": [W, H],
                             "timings_ms": {"model": round((time.perf_counter() - t0) * 1e3, 2)}, "extra": out.extra})

    return Starlette(routes=[Route("/health", health), Route("/segment", segment, methods=["POST"])],
                     exception_handlers={Refused: on_refused})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=os.environ.get("AERMANI_SAM_MODEL", "facebook/sam3"),
                    help="HF id (facebook/sam3, facebook/sam2.1-hiera-large) or a local checkpoint directory")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8766)
    ap.add_argument("--device", default=None, help="cuda (default when available) or cpu")
    ap.add_argument("--dtype", default=None, choices=("float32", "float16", "bfloat16"))
    ap.add_argument("--prompts", default="points,text", help="SAM 3: load the click/box model (points), the name model (text) or both")
    args = ap.parse_args(argv)
    import uvicorn

    from pipeline.segment.sam import SamEngine
    engine = SamEngine.load(args.model, args.device, args.dtype, prompts=tuple(args.prompts.split(",")))
    print(f"serve_sam: {engine.model_id} ({engine.family}) on {engine.device}, text prompts: {engine.understands_text}",
          flush=True)
    uvicorn.run(create_app(engine, api_key=os.environ.get("AERMANI_SAM_API_KEY")), host=args.host, port=args.port,
                log_level="warning")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
