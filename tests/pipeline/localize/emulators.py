"""Wire-format emulators of the model providers, as real HTTP servers on 127.0.0.1.

Each emulator implements the documented request/response shapes (../shared/docs/editor-apis.md),
records every request (method, path, headers, body, parsed JSON/form) for the tests to assert,
and "edits" the received image like a model would: resize to the provider's output size and draw
a neon-green dot where the test said the goal is. Faults are scripted with `fail_next`.
"""
from __future__ import annotations

import base64
import email.parser
import email.policy
import io
import itertools
import json
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

NEON = (57, 255, 20)


# ----------------------------------------------------------------------------- images
def synthetic_scene(w: int = 640, h: int = 480, seed: int = 0) -> np.ndarray:
    """A textured table-top-like RGB scene without neon green (smooth shading + boxes + noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.zeros((h, w, 3), np.float32)
    img[..., 0] = 120 + 60 * np.sin(xx / 57.0) + 30 * (yy / h)
    img[..., 1] = 100 + 40 * np.cos(yy / 41.0)
    img[..., 2] = 90 + 50 * np.sin((xx + yy) / 83.0)
    for _ in range(8):
        x0, y0 = int(rng.integers(0, w - 80)), int(rng.integers(0, h - 80))
        x1, y1 = x0 + int(rng.integers(30, 150)), y0 + int(rng.integers(30, 120))
        col = rng.integers(20, 230, 3).astype(np.float32)
        col[1] = min(col[1], col[0] + 10)  # keep it from being green
        img[y0:y1, x0:x1] = col
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def png_bytes(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert arr is not None, "emulator received an undecodable image"
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def draw_edit(received: np.ndarray, out_size: tuple[int, int], dot_xy: tuple[float, float] | None,
              radius_px: float = 6.0) -> np.ndarray:
    """What a well-behaved editor returns: the received image at out_size with a dot at dot_xy
    (given in *received* pixel coordinates)."""
    rh, rw = received.shape[:2]
    ow, oh = out_size
    out = cv2.resize(received, (ow, oh), interpolation=cv2.INTER_LINEAR)
    if dot_xy is not None:
        cx, cy = dot_xy[0] * ow / rw, dot_xy[1] * oh / rh
        # draw with 4-bit subpixel precision so the centroid is exact to a fraction of a pixel
        cv2.circle(out, (int(round(cx * 16)), int(round(cy * 16))), int(round(radius_px * 16)), NEON, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return out


def bomb_png(w: int = 30000, h: int = 30000) -> bytes:
    """A tiny file whose header claims w x h pixels (a decompression bomb shape)."""
    import struct
    import zlib

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b"")


# ----------------------------------------------------------------------------- server core
@dataclass
class Req:
    method: str
    path: str
    query: dict[str, list[str]]
    headers: dict[str, str]
    body: bytes
    t: float = field(default_factory=time.monotonic)

    @property
    def json(self) -> Any:
        return json.loads(self.body)

    def form(self) -> dict[str, Any]:
        """multipart/form-data -> {name: str | (filename, bytes, content_type)}."""
        ctype = self.headers.get("content-type", "")
        msg = email.parser.BytesParser(policy=email.policy.HTTP).parsebytes(
            b"Content-Type: " + ctype.encode() + b"\r\n\r\n" + self.body)
        out: dict[str, Any] = {}
        for part in msg.iter_parts():
            name = part.get_param("name", header="content-disposition")
            payload = part.get_payload(decode=True)
            fn = part.get_filename()
            out[name] = (fn, payload, part.get_content_type()) if fn else payload.decode()
        return out


@dataclass
class Resp:
    status: int = 200
    body: bytes | dict | list | str = b""
    headers: dict[str, str] = field(default_factory=dict)

    def encode(self) -> tuple[bytes, dict[str, str]]:
        h = dict(self.headers)
        if isinstance(self.body, (dict, list)):
            h.setdefault("Content-Type", "application/json")
            return json.dumps(self.body).encode(), h
        if isinstance(self.body, str):
            h.setdefault("Content-Type", "text/plain; charset=utf-8")
            return self.body.encode(), h
        return self.body, h


@dataclass
class Fault:
    resp: Resp
    times: int = 1
    path_re: str | None = None
    delay_s: float = 0.0


class Emulator:
    """Base: a threaded HTTP server; subclasses implement `route(req) -> Resp`."""

    def __init__(self, api_key: str = "test-key-0123456789abcdef", scene_size: tuple[int, int] = (640, 480),
                 dot: tuple[float, float] | None = (400.0, 300.0), delay_s: float = 0.0):
        self.api_key = api_key
        self.scene_size = scene_size
        self.dot = dot                          # goal pixel on the *scene* (input) grid
        self.dot_fn: Callable[[int, int], tuple[float, float] | None] | None = None
        self.delay_s = delay_s
        self.requests: list[Req] = []
        self.faults: list[Fault] = []
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._png_cache: dict[Any, bytes] = {}
        self._edit_lock = threading.Lock()
        self.server: ThreadingHTTPServer | None = None

    # where the dot goes in an image of size rw x rh that the client sent
    def dot_in_received(self, rw: int, rh: int) -> tuple[float, float] | None:
        if self.dot_fn is not None:
            return self.dot_fn(rw, rh)
        if self.dot is None:
            return None
        W, H = self.scene_size
        return self.dot[0] * rw / W, self.dot[1] * rh / H

    def edited_png(self, received: np.ndarray, out_size: tuple[int, int]) -> bytes:
        """Memoised: the emulator shares the test's CPU, so repeated identical edits must cost
        ~nothing or a concurrency measurement would time the emulator instead of the client."""
        import hashlib
        rh, rw = received.shape[:2]
        dot = self.dot_in_received(rw, rh)
        key = (hashlib.sha1(received.tobytes()).hexdigest(), tuple(out_size), dot)
        with self._edit_lock:   # concurrent identical requests: one computes, the rest reuse it
            hit = self._png_cache.get(key)
            if hit is None:
                hit = self._png_cache[key] = png_bytes(draw_edit(received, out_size, dot))
        return hit

    def fail_next(self, status: int, body: Any = b"", headers: dict[str, str] | None = None, times: int = 1,
                  path_re: str | None = None, delay_s: float = 0.0) -> None:
        self.faults.append(Fault(Resp(status, body, headers or {}), times, path_re, delay_s))

    def next_id(self) -> str:
        return f"req{next(self._ids):04d}"

    def matching(self, pattern: str) -> list[Req]:
        return [r for r in self.requests if re.search(pattern, r.path)]

    @property
    def url(self) -> str:
        assert self.server is not None
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def route(self, req: Req) -> Resp:  # pragma: no cover - abstract
        raise NotImplementedError

    def _handle(self, req: Req) -> tuple[Resp, float]:
        with self._lock:
            self.requests.append(req)
            for f in self.faults:
                if f.times > 0 and (f.path_re is None or re.search(f.path_re, req.path)):
                    f.times -= 1
                    return f.resp, f.delay_s
        if self.delay_s:
            time.sleep(self.delay_s)
        try:
            return self.route(req), 0.0
        except Exception as e:  # an emulator bug must show up in the test, not hang it
            return Resp(599, {"emulator_error": repr(e)}), 0.0

    def start(self) -> "Emulator":
        emu = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *a):  # quiet
                pass

            def _any(self):
                n = int(self.headers.get("Content-Length") or 0)
                body = self.rfile.read(n) if n else b""
                parts = urlsplit(self.path)
                req = Req(self.command, parts.path, parse_qs(parts.query),
                          {k.lower(): v for k, v in self.headers.items()}, body)
                resp, delay = emu._handle(req)
                if delay:
                    time.sleep(delay)
                data, hdrs = resp.encode()
                self.send_response(resp.status)
                for k, v in hdrs.items():
                    self.send_header(k, v)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                try:
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            do_GET = do_POST = do_PUT = do_DELETE = _any

        class Server(ThreadingHTTPServer):
            daemon_threads = True
            request_queue_size = 256
            allow_reuse_address = True

            def handle_error(self, request, client_address):  # a client that hung up is not an error
                if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
                    return
                super().handle_error(request, client_address)

        self.server = Server(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def unauthorized(status: int = 401, body: Any = None) -> Resp:
    return Resp(status, body if body is not None else {"detail": "Unauthorized"})


# ----------------------------------------------------------------------------- Gemini
GEMINI_SIZES = {  # (model family, aspect) -> output size, from the docs' tables
    ("flash", "4:3"): (1184, 864), ("flash", "16:9"): (1344, 768), ("flash", "1:1"): (1024, 1024),
    ("pro", "4:3"): (1200, 896), ("pro", "16:9"): (1376, 768), ("pro", "1:1"): (1024, 1024),
    ("pro", "21:9"): (1584, 672), ("flash", "21:9"): (1536, 672),
}


class GeminiEmulator(Emulator):
    """POST /v1beta/models/{model}:generateContent (image models and Robotics-ER text answers)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.thoughts = 0            # draft "thought" image parts before the final one
        self.safety_block: str | None = None   # finishReason to answer with (HTTP 200, no image)
        self.prompt_block: str | None = None
        self.er_answer: Callable[[int, int], str] | None = None

    def route(self, req: Req) -> Resp:
        m = re.fullmatch(r"/v1beta/models/([^/:]+):generateContent", req.path)
        if req.method != "POST" or not m:
            return Resp(404, {"error": {"code": 404, "message": f"no route {req.path}", "status": "NOT_FOUND"}})
        if req.headers.get("x-goog-api-key") != self.api_key:
            return Resp(400, {"error": {"code": 400, "message": "API key not valid. Please pass a valid API key.",
                                        "status": "INVALID_ARGUMENT",
                                        "details": [{"@type": "type.googleapis.com/google.rpc.ErrorInfo",
                                                     "reason": "API_KEY_INVALID"}]}})
        model = m.group(1)
        body = req.json
        parts = body["contents"][0]["parts"]
        inline = next(p.get("inline_data") or p.get("inlineData") for p in parts if "inline_data" in p or "inlineData" in p)
        received = decode_png(base64.b64decode(inline["data"]))
        if self.prompt_block:
            return Resp(200, {"promptFeedback": {"blockReason": self.prompt_block}})
        if "robotics-er" in model:
            rh, rw = received.shape[:2]
            text = self.er_answer(rw, rh) if self.er_answer else self._er_default(rw, rh)
            return Resp(200, {"candidates": [{"content": {"role": "model", "parts": [
                {"text": "thinking...", "thought": True}, {"text": text}]}, "finishReason": "STOP"}]})
        if self.safety_block:
            return Resp(200, {"candidates": [{"finishReason": self.safety_block,
                                              "finishMessage": "Unable to show the generated image."}],
                              "modelVersion": model})
        aspect = body["generationConfig"]["imageConfig"].get("aspectRatio", "1:1")
        fam = "pro" if "pro" in model else "flash"
        out = GEMINI_SIZES.get((fam, aspect), (1024, 1024))
        out_parts: list[dict] = []
        rh, rw = received.shape[:2]
        for i in range(self.thoughts):  # drafts with the dot somewhere wrong: must be skipped
            draft = png_bytes(draw_edit(received, out, (rw * 0.1 + 20 * i, rh * 0.1)))
            out_parts.append({"inlineData": {"mimeType": "image/png", "data": base64.b64encode(draft).decode()},
                              "thought": True})
        out_parts.append({"text": "Here is the edited image."})
        out_parts.append({"inlineData": {"mimeType": "image/png",
                                         "data": base64.b64encode(self.edited_png(received, out)).decode()},
                          "thoughtSignature": "c2ln"})
        return Resp(200, {"candidates": [{"content": {"role": "model", "parts": out_parts}, "finishReason": "STOP"}],
                          "usageMetadata": {"promptTokenCount": 1290, "candidatesTokenCount": 1120}, "modelVersion": model})

    def _er_default(self, rw: int, rh: int) -> str:
        d = self.dot_in_received(rw, rh)
        if d is None:
            return "```json\n[]\n```"
        y, x = round(d[1] / rh * 1000), round(d[0] / rw * 1000)
        return f'```json\n[{{"point": [{y}, {x}], "label": "placement spot"}}]\n```'


# ----------------------------------------------------------------------------- OpenAI
class OpenAIEmulator(Emulator):
    """POST /v1/images/edits (multipart) and POST /v1/chat/completions (pointing models)."""

    SIZES = {"1024x1024", "1536x1024", "1024x1536", "auto"}

    def __init__(self, require_key: bool = True, **kw):
        super().__init__(**kw)
        self.require_key = require_key
        self.chat_answer: Callable[[int, int], str] | None = None

    def route(self, req: Req) -> Resp:
        if self.require_key and req.headers.get("authorization") != f"Bearer {self.api_key}":
            return Resp(401, {"error": {"message": "Incorrect API key provided: sk-***.", "type": "invalid_request_error",
                                        "param": None, "code": "invalid_api_key"}})
        if req.path == "/v1/images/edits":
            form = req.form()
            size = form.get("size", "auto")
            if size not in self.SIZES:
                return Resp(400, {"error": {"message": f"Invalid value: '{size}'.", "type": "invalid_request_error",
                                            "param": "size", "code": "invalid_value"}})
            received = decode_png(form["image"][1])
            out = tuple(int(v) for v in size.split("x")) if size != "auto" else (1024, 1024)
            b64 = base64.b64encode(self.edited_png(received, out)).decode()
            return Resp(200, {"created": int(time.time()), "data": [{"b64_json": b64}],
                              "usage": {"input_tokens": 50, "output_tokens": 4160}})
        if req.path == "/v1/chat/completions":
            body = req.json
            content = body["messages"][0]["content"]
            url = next(c["image_url"]["url"] for c in content if c.get("type") == "image_url")
            received = decode_png(base64.b64decode(url.partition(",")[2]))
            rh, rw = received.shape[:2]
            text = self.chat_answer(rw, rh) if self.chat_answer else "no answer configured"
            return Resp(200, {"id": "chatcmpl-1", "object": "chat.completion", "model": body.get("model"),
                              "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                                           "finish_reason": "stop"}]})
        return Resp(404, {"error": {"message": "not found"}})


# ----------------------------------------------------------------------------- fal
def fal_output_size(model: str, rw: int, rh: int) -> tuple[int, int]:
    if "kontext" in model:   # nearest Kontext bucket; 4:3 -> 1184x880 (docs)
        return (1184, 880) if abs(rw / rh - 4 / 3) < 0.05 else (1024, 1024)
    if "kling" in model:
        return (1280, 960)
    # Qwen: ~1 MP at the input aspect, sides multiple of 32 then 16 -> 640x480 gives 1184x896
    s = (1024 * 1024 / (rw * rh)) ** 0.5
    return int(round(rw * s / 32) * 32) // 16 * 16, int(round(rh * s / 32) * 32) // 16 * 16


class FalEmulator(Emulator):
    """queue.fal.run: submit -> status (IN_QUEUE/IN_PROGRESS 202, COMPLETED 200) -> result; cancel; CDN."""

    def __init__(self, queue_polls: int = 1, progress_polls: int = 1, **kw):
        super().__init__(**kw)
        self.queue_polls = queue_polls
        self.progress_polls = progress_polls
        self.jobs: dict[str, dict[str, Any]] = {}
        self.files: dict[str, bytes] = {}
        self.nsfw = False
        self.never_finish = False

    def _auth_ok(self, req: Req) -> bool:
        return req.headers.get("authorization") == f"Key {self.api_key}"

    def _load_ref(self, ref: str) -> np.ndarray:
        if ref.startswith("data:"):
            return decode_png(base64.b64decode(ref.partition(",")[2]))
        fid = ref.rsplit("/", 1)[-1]
        return decode_png(self.files[fid])

    def route(self, req: Req) -> Resp:
        p = req.path
        if p.startswith("/files/"):
            return Resp(200, self.files[p.rsplit("/", 1)[-1]], {"Content-Type": "image/png"})
        if p.startswith("/cdn/"):      # the uploaded scene, as the CDN would serve it
            return Resp(200, self.files[p.rsplit("/", 1)[-1]], {"Content-Type": "image/png"})
        if p.startswith("/cdn-put/") and req.method == "PUT":
            self.files[p.rsplit("/", 1)[-1]] = req.body
            return Resp(200, b"")
        if not self._auth_ok(req):
            return unauthorized()
        if p == "/storage/upload/initiate":
            fid = self.next_id() + ".png"
            return Resp(200, {"upload_url": f"{self.url}/cdn-put/{fid}", "file_url": f"{self.url}/cdn/{fid}"})
        m = re.fullmatch(r"/([^/]+)/([^/]+)/requests/([^/]+)(/status|/cancel)?", p)
        if m:
            job = self.jobs.get(m.group(3))
            if job is None:
                return Resp(404, {"detail": "Request not found"})
            if m.group(4) == "/cancel":
                job["cancelled"] = True
                return Resp(202, {"status": "CANCELLATION_REQUESTED"})
            if m.group(4) == "/status":
                job["polls"] += 1
                if self.never_finish or job["polls"] <= self.queue_polls:
                    return Resp(202, {"status": "IN_QUEUE", "queue_position": 0, "request_id": m.group(3),
                                      "response_url": job["response_url"]})
                if job["polls"] <= self.queue_polls + self.progress_polls:
                    return Resp(202, {"status": "IN_PROGRESS", "request_id": m.group(3), "logs": []})
                return Resp(200, {"status": "COMPLETED", "request_id": m.group(3), "logs": [],
                                  "metrics": {"inference_time": 1.2}})
            return Resp(200, job["result"])
        if req.method == "POST":   # submit: /{owner}/{app}[/{subpath}]
            model = p.strip("/")
            body = req.json
            ref = body.get("image_url") or (body.get("image_urls") or [None])[0]
            if not isinstance(ref, str) or not body.get("prompt"):
                return Resp(422, {"detail": [{"loc": ["body", "image_url"], "msg": "field required", "type": "missing"}]})
            received = self._load_ref(ref)
            rid = self.next_id()
            owner_app = "/".join(model.split("/")[:2])      # status/result URLs drop the subpath
            base = f"{self.url}/{owner_app}/requests/{rid}"
            out = fal_output_size(model, received.shape[1], received.shape[0])
            fid = rid + ".png"
            self.files[fid] = self.edited_png(received, out)
            self.jobs[rid] = {"model": model, "polls": 0, "cancelled": False, "response_url": base,
                              "result": {"images": [{"url": f"{self.url}/files/{fid}", "width": out[0], "height": out[1],
                                                     "content_type": "image/png"}],
                                         "seed": 42, "has_nsfw_concepts": [self.nsfw], "prompt": body["prompt"]}}
            return Resp(200, {"request_id": rid, "status": "IN_QUEUE", "queue_position": 0,
                              "status_url": f"{base}/status", "response_url": base, "cancel_url": f"{base}/cancel"})
        return Resp(405, {"detail": "Method Not Allowed"})


# ----------------------------------------------------------------------------- Replicate
class ReplicateEmulator(Emulator):
    """api.replicate.com: create prediction (Prefer: wait), get (starting/processing/succeeded), cancel."""

    def __init__(self, pending_polls: int = 2, finish_within_wait: bool = False, **kw):
        super().__init__(**kw)
        self.pending_polls = pending_polls
        self.finish_within_wait = finish_within_wait
        self.preds: dict[str, dict[str, Any]] = {}
        self.files: dict[str, bytes] = {}
        self.fail_with: str | None = None

    def _view(self, pid: str) -> dict[str, Any]:
        p = self.preds[pid]
        return {k: v for k, v in p.items() if not k.startswith("_")}

    def route(self, req: Req) -> Resp:
        p = req.path
        if p.startswith("/files/"):
            return Resp(200, self.files[p.rsplit("/", 1)[-1]], {"Content-Type": "image/png"})
        if req.headers.get("authorization") != f"Bearer {self.api_key}":
            return Resp(401, {"title": "Unauthenticated", "detail": "You did not pass a valid authentication token",
                              "status": 401})
        m = re.fullmatch(r"/v1/models/([^/]+)/([^/]+)/predictions", p)
        if m and req.method == "POST":
            model = f"{m.group(1)}/{m.group(2)}"
            inp = req.json["input"]
            ref = inp.get("input_image") or (inp.get("image") or [None])[0]
            if not isinstance(ref, str) or not inp.get("prompt"):
                return Resp(422, {"detail": "- input: image is required", "status": 422})
            received = decode_png(base64.b64decode(ref.partition(",")[2]))
            pid = self.next_id()
            fid = pid + ".png"
            self.files[fid] = self.edited_png(received, (received.shape[1], received.shape[0]) if "qwen" in model
                                              else fal_output_size("kontext", received.shape[1], received.shape[0]))
            url = f"{self.url}/files/{fid}"
            self.preds[pid] = {"id": pid, "model": model, "status": "starting", "input": {"prompt": inp["prompt"]},
                               "output": None, "error": None,
                               "urls": {"get": f"{self.url}/v1/predictions/{pid}", "cancel": f"{self.url}/v1/predictions/{pid}/cancel"},
                               "_output": [url] if "qwen" in model else url, "_polls": 0}
            if self.finish_within_wait:
                self._finish(pid)
            return Resp(201, self._view(pid))
        m = re.fullmatch(r"/v1/predictions/([^/]+)(/cancel)?", p)
        if m and m.group(1) in self.preds:
            pid = m.group(1)
            pred = self.preds[pid]
            if m.group(2):
                pred["status"] = "canceled"
                return Resp(200, self._view(pid))
            pred["_polls"] += 1
            if pred["status"] in ("starting", "processing"):
                if pred["_polls"] >= self.pending_polls:
                    self._finish(pid)
                else:
                    pred["status"] = "processing"
            return Resp(200, self._view(pid))
        return Resp(404, {"detail": "Not found."})

    def _finish(self, pid: str) -> None:
        pred = self.preds[pid]
        if self.fail_with:
            pred.update(status="failed", error=self.fail_with)
        else:
            pred.update(status="succeeded", output=pred["_output"], metrics={"predict_time": 3.1})


# ----------------------------------------------------------------------------- out of process
def _serve_in_child(cls_name: str, kwargs: dict[str, Any], q: Any) -> None:
    emu = globals()[cls_name](**kwargs).start()
    q.put(emu.url)
    threading.Event().wait()


class emulator_process:
    """Run an emulator in its own process, so timing measurements see only the client's cost
    (an in-process emulator competes with the client for the GIL and the cores)."""

    def __init__(self, cls_name: str = "GeminiEmulator", **kwargs: Any):
        import multiprocessing
        ctx = multiprocessing.get_context("spawn")
        self._q = ctx.Queue()
        self._p = ctx.Process(target=_serve_in_child, args=(cls_name, kwargs, self._q), daemon=True)
        self.url = ""

    def __enter__(self) -> "emulator_process":
        self._p.start()
        self.url = self._q.get(timeout=60)
        return self

    def __exit__(self, *exc: Any) -> None:
        self._p.terminate()
        self._p.join(5)
