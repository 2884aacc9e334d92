#!/usr/bin/env python
"""Reference self-hosted editor for the `http` backend: wraps diffusers' QwenImageEditPipeline or
FluxKontextPipeline behind the small contract of pipeline/localize/editors/http.py.

    pip install -e '.[gpu]'          # torch, diffusers, transformers, accelerate
    python scripts/serve_diffusers_editor.py --model qwen --port 8765
    AERMANI_HTTP_BASE_URL=http://gpu-box:8765 aermani-place models --check http

    POST /edit  JSON {"image": <base64 PNG/JPEG>, "prompt": str, "params": {"steps", "seed", ...}}
      -> 200 image/png, header X-Aermani-Sizes: {"in_size", "proc_size", "out_size"}
      -> 4xx/5xx JSON {"error": "..."}
    GET /health -> {"ok": true, "model": ...}

torch/diffusers are imported only when a real model is loaded, so the request handling can be
tested (and this file imported) without them. One GPU job at a time (a lock); the HTTP side stays
responsive because generation runs in a worker thread.
"""
from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import sys
import threading
from pathlib import Path
from typing import Any, Protocol

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from server.model_http import MAX_REQUEST_BYTES, Refused, decode_image, error, on_refused, read_json  # noqa: E402

ALLOWED_PARAMS = {"steps", "seed", "true_cfg_scale", "guidance_scale", "negative_prompt"}

MODELS = {"qwen": "Qwen/Qwen-Image-Edit", "qwen-2509": "Qwen/Qwen-Image-Edit-2509",
          "kontext": "black-forest-labs/FLUX.1-Kontext-dev"}


class Editor(Protocol):
    """What the server needs: PIL image + prompt + params -> (PIL image, processed (w, h))."""

    model_id: str

    def edit(self, image: Any, prompt: str, params: dict[str, Any]) -> tuple[Any, tuple[int, int]]: ...


class DiffusersEditor:
    """The real thing; `pipe` may be injected (tests pass a fake object with the same call shape)."""

    def __init__(self, kind: str, model_id: str | None = None, pipe: Any = None, device: str = "cuda"):
        self.kind = "kontext" if "kontext" in kind.lower() else "qwen"
        self.model_id = model_id or MODELS.get(kind, kind)
        self.device = device
        self.pipe = pipe if pipe is not None else self._load()

    def _load(self) -> Any:
        import torch  # lazy: optional [gpu] dependency group
        if self.kind == "kontext":
            from diffusers import FluxKontextPipeline as P
        elif "2509" in self.model_id or "2511" in self.model_id:
            from diffusers import QwenImageEditPlusPipeline as P
        else:
            from diffusers import QwenImageEditPipeline as P
        pipe = P.from_pretrained(self.model_id, torch_dtype=torch.bfloat16)
        return pipe.to(self.device)

    def _generator(self, seed: int | None) -> Any:
        if seed is None:
            return None
        try:
            import torch
        except ImportError:   # fake pipelines in tests
            return None
        return torch.Generator(device=self.device).manual_seed(int(seed))

    @staticmethod
    def kontext_bucket(w: int, h: int) -> tuple[int, int]:
        """The Kontext training resolution nearest the input aspect. Passing it as width/height
        keeps the whole scene: without it the output is 1024x1024 and crops (diffusers #11886)."""
        try:
            from diffusers.pipelines.flux.pipeline_flux_kontext import PREFERRED_KONTEXT_RESOLUTIONS as R
        except ImportError:   # (width, height), as diffusers lists them
            R = [(672, 1568), (688, 1504), (720, 1456), (752, 1392), (800, 1328), (832, 1248), (880, 1184),
                 (944, 1104), (1024, 1024), (1104, 944), (1184, 880), (1248, 832), (1328, 800), (1392, 752),
                 (1456, 720), (1504, 688), (1568, 672)]
        return min(((int(bw), int(bh)) for bw, bh in R), key=lambda s: abs(s[0] / s[1] - w / h))

    def edit(self, image: Any, prompt: str, params: dict[str, Any]) -> tuple[Any, tuple[int, int]]:
        gen = self._generator(params.get("seed"))
        if self.kind == "kontext":
            w, h = self.kontext_bucket(*image.size)
            out = self.pipe(image=image, prompt=prompt, guidance_scale=float(params.get("guidance_scale", 2.5)),
                            num_inference_steps=int(params.get("steps", 28)), width=w, height=h, generator=gen)
            proc = (w, h)
        else:
            # true CFG needs a negative prompt (a blank one is enough); guidance_scale is ignored.
            out = self.pipe(image=[image] if "2509" in self.model_id or "2511" in self.model_id else image,
                            prompt=prompt, negative_prompt=params.get("negative_prompt", " "),
                            true_cfg_scale=float(params.get("true_cfg_scale", 4.0)),
                            num_inference_steps=int(params.get("steps", 50)), generator=gen)
            proc = None
        result = out.images[0]
        return result, proc or tuple(result.size)


def create_app(editor: Editor, max_request_bytes: int = MAX_REQUEST_BYTES, api_key: str | None = None):
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import JSONResponse, Response
    from starlette.routing import Route

    gpu_lock = threading.Lock()

    async def health(request: Request) -> Response:
        return JSONResponse({"ok": True, "model": editor.model_id})

    async def edit(request: Request) -> Response:
        body = await read_json(request, api_key, max_request_bytes, "{image, prompt, params}")
        if not isinstance(body, dict) or not isinstance(body.get("prompt"), str) or not body["prompt"].strip():
            return error(400, "prompt must be a non-empty string")
        params = body.get("params") or {}
        if not isinstance(params, dict) or set(params) - ALLOWED_PARAMS:
            return error(400, f"params may only hold {sorted(ALLOWED_PARAMS)}")
        img = decode_image(body.get("image", ""))

        def run():
            with gpu_lock:
                return editor.edit(img, body["prompt"], params)
        try:
            out, proc = await asyncio.to_thread(run)
        except Exception as e:  # report, keep serving
            return error(500, f"generation failed: {type(e).__name__}: {str(e)[:300]}")
        buf = io.BytesIO()
        out.convert("RGB").save(buf, format="PNG")
        sizes = {"in_size": list(img.size), "proc_size": list(proc), "out_size": list(out.size)}
        return Response(buf.getvalue(), media_type="image/png", headers={"X-Aermani-Sizes": json.dumps(sizes)})

    return Starlette(routes=[Route("/health", health), Route("/edit", edit, methods=["POST"])],
                     exception_handlers={Refused: on_refused})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="qwen", help=f"qwen | qwen-2509 | kontext | a HF model id ({', '.join(MODELS.values())})")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8765)
    ap.add_argument("--device", default="cuda")
    args = ap.parse_args(argv)
    import uvicorn
    kind = "kontext" if "kontext" in args.model.lower() else "qwen"
    editor = DiffusersEditor(kind, MODELS.get(args.model, args.model), device=args.device)
    uvicorn.run(create_app(editor, api_key=os.environ.get("AERMANI_HTTP_API_KEY")), host=args.host, port=args.port)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
