"""Shared machinery of the image-edit backends.

EditLocalizer.localize: validate -> structured prompt -> provider call (subclass `_edit`, under a
deadline and the backend's concurrency limit) -> safe decode (byte and pixel caps) -> undo any
padding/cropping we applied -> detect_marker(original, edited) -> LocalizationResult.

CPU work (PNG encode/decode, marker detection) runs in a worker thread so that many concurrent
localize() calls on one event loop overlap their network waits.
"""
from __future__ import annotations

import asyncio
import base64
import functools
import binascii
import hashlib
import io
import logging
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, ClassVar

import cv2
import numpy as np

from ...errors import InputError, Status
from ...lru import LRU
from ...prompt import edit_prompt
from ..base import LocalizationResult
from ..calling import ProviderClient, ProviderError, Redactor, limiter, truncate
from ..marker import MarkerConfig, PreparedInput, detect_marker, prepare_input
from ..settings import BackendSettings, make_settings

log = logging.getLogger("aermani.localize")


# ----------------------------------------------------------------------------- images
def check_input_image(image_rgb: Any, field_name: str = "image_rgb") -> np.ndarray:
    if not isinstance(image_rgb, np.ndarray) or image_rgb.ndim != 3 or image_rgb.shape[2] not in (3, 4):
        raise InputError(field_name, f"must be an HxWx3 uint8 RGB array, got shape {getattr(image_rgb, 'shape', None)}")
    if image_rgb.dtype != np.uint8:
        raise InputError(field_name, f"must be uint8, got {image_rgb.dtype}")
    if min(image_rgb.shape[:2]) < 16:
        raise InputError(field_name, f"is too small ({image_rgb.shape[1]}x{image_rgb.shape[0]})")
    return np.ascontiguousarray(image_rgb[..., :3])


def encode_image(rgb: np.ndarray, fmt: str = "png", quality: int = 95) -> bytes:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt in ("jpg", "jpeg") else []
    ok, buf = cv2.imencode("." + ("jpg" if fmt == "jpeg" else fmt), bgr, params)
    if not ok:
        raise InputError("image_rgb", f"could not be encoded as {fmt}")
    return buf.tobytes()


_ENCODED = LRU(8)  # (digest, shape, fmt) -> encoded bytes of the last few inputs


def _encode_cached(rgb: np.ndarray, fmt: str) -> bytes:
    """A console sends the same scene image with every job on it: hashing it (~1 ms) costs a tenth
    of encoding it again."""
    key = (hashlib.blake2b(rgb.data, digest_size=16).digest(), rgb.shape, fmt)
    return _ENCODED.get(key, lambda: encode_image(rgb, fmt))


async def encode_async(rgb: np.ndarray, fmt: str = "png") -> bytes:
    return await asyncio.to_thread(_encode_cached, np.ascontiguousarray(rgb), fmt)


def data_uri(data: bytes, mime: str = "image/png") -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def b64decode_strict(text: Any, what: str = "image data") -> bytes:
    """Base64 (optionally a data: URI) -> bytes; truncated or non-base64 text is editor_malformed."""
    if not isinstance(text, str) or not text:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is empty or not a string")
    if text.startswith("data:"):
        text = text.partition(",")[2]
    text = "".join(text.split())
    try:
        return base64.b64decode(text + "=" * (-len(text) % 4), validate=True)
    except (binascii.Error, ValueError) as e:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is not valid base64 ({e})") from None


def decode_image(data: bytes, *, max_pixels: int, what: str = "edited image") -> np.ndarray:
    """Bytes -> HxWx3 uint8 RGB, refusing truncated files and decompression bombs.

    The pixel count is read from the header and checked *before* any pixel data is decoded."""
    from PIL import Image, UnidentifiedImageError  # pillow is a core dependency; import kept local

    if not data:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is empty (0 bytes)")
    try:
        with warnings.catch_warnings():   # our own cap below is stricter than PIL's warning
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(io.BytesIO(data))
        with im:
            w, h = im.size
            if w * h > max_pixels:
                raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is {w}x{h} = {w * h / 1e6:.0f} MP, over the "
                                    f"{max_pixels / 1e6:.0f} MP cap (max_image_megapixels); refusing to decode it")
            if min(w, h) < 16:
                raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is only {w}x{h} pixels")
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float64)
                arr = np.clip(arr / max(1.0, float(arr.max())) * 255.0, 0, 255).astype(np.uint8)
                rgb = np.repeat(arr[..., None], 3, axis=2)
            else:
                if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
                    im = im.convert("RGBA")
                    bg = Image.new("RGBA", im.size, (0, 0, 0, 255))
                    im = Image.alpha_composite(bg, im)
                rgb = np.asarray(im.convert("RGB"), dtype=np.uint8)
    except ProviderError:
        raise
    except Image.DecompressionBombError:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} claims a gigantic size, over the {max_pixels / 1e6:.0f} MP "
                            "cap (max_image_megapixels); refusing to decode it") from None
    except UnidentifiedImageError as e:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is not a readable image ({truncate(e, 160)})") from None
    except (OSError, ValueError, SyntaxError, EOFError, MemoryError) as e:  # truncated / corrupt streams
        raise ProviderError(Status.EDITOR_MALFORMED, f"{what} is corrupt or truncated ({truncate(e, 160)})") from None
    return np.ascontiguousarray(rgb)


# ----------------------------------------------------------------------------- framing
@dataclass(frozen=True)
class Framing:
    """How the sent image relates to the input: input pixel (x, y) is canvas pixel
    (x + pad_x, y + pad_y) of a canvas canvas_w x canvas_h (input pixels, negative pad = crop),
    then resized to send_w x send_h (0 = sent at canvas size)."""

    in_w: int
    in_h: int
    canvas_w: int
    canvas_h: int
    pad_x: int = 0
    pad_y: int = 0
    send_w: int = 0
    send_h: int = 0

    @property
    def identity(self) -> bool:
        return (self.canvas_w, self.canvas_h, self.pad_x, self.pad_y) == (self.in_w, self.in_h, 0, 0) and not self.send_w

    def to_json(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in ("in_w", "in_h", "canvas_w", "canvas_h", "pad_x", "pad_y", "send_w", "send_h")}


PAD_GREY = (127, 127, 127)


def frame_to_aspect(image: np.ndarray, aspect: float, mode: str = "pad",
                    send_size: tuple[int, int] | None = None) -> tuple[np.ndarray, Framing]:
    """Pad (or centre-crop) the image to width/height = aspect, optionally resize to send_size."""
    h, w = image.shape[:2]
    if mode == "pad":
        if w / h < aspect:
            cw, ch = int(round(h * aspect)), h
        else:
            cw, ch = w, int(round(w / aspect))
    else:
        if w / h > aspect:
            cw, ch = int(round(h * aspect)), h
        else:
            cw, ch = w, int(round(w / aspect))
    px, py = (cw - w) // 2, (ch - h) // 2
    if mode == "pad":
        canvas = np.empty((ch, cw, 3), np.uint8)
        canvas[:] = PAD_GREY
        canvas[py:py + h, px:px + w] = image
    else:
        canvas = image[-py:-py + ch, -px:-px + cw].copy()
    sw, sh = send_size if send_size else (0, 0)
    if send_size and (sw, sh) != (cw, ch):
        canvas = cv2.resize(canvas, (sw, sh), interpolation=cv2.INTER_AREA if sw * sh < cw * ch else cv2.INTER_LINEAR)
    return canvas, Framing(w, h, cw, ch, px, py, sw, sh)


def unframe(edited: np.ndarray, fr: Framing, original: np.ndarray) -> np.ndarray:
    """Undo frame_to_aspect: the edited image in the input's framing (at the edited image's scale
    for padding; crops are pasted back into the original so the rest of the scene is unchanged)."""
    if fr.identity:
        return edited
    eh, ew = edited.shape[:2]
    sx, sy = ew / fr.canvas_w, eh / fr.canvas_h     # edited pixels per canvas (input) pixel, per axis
    if fr.pad_x >= 0 and fr.pad_y >= 0:
        x0, y0 = int(round(fr.pad_x * sx)), int(round(fr.pad_y * sy))
        x1, y1 = int(round((fr.pad_x + fr.in_w) * sx)), int(round((fr.pad_y + fr.in_h) * sy))
        return np.ascontiguousarray(edited[y0:y1, x0:x1])
    # crop: bring the edit back to canvas scale and paste it into the original
    out = original.copy()
    patch = cv2.resize(edited, (fr.canvas_w, fr.canvas_h), interpolation=cv2.INTER_AREA if sx > 1 else cv2.INTER_LINEAR)
    ox, oy = -fr.pad_x, -fr.pad_y
    out[oy:oy + fr.canvas_h, ox:ox + fr.canvas_w] = patch
    return out


def nearest_aspect(w: int, h: int, choices: dict[str, float]) -> tuple[str, float]:
    """The supported ratio closest to w/h in log space."""
    a = np.log(w / h)
    return min(choices.items(), key=lambda kv: abs(np.log(kv[1]) - a))


# ----------------------------------------------------------------------------- decode + detect
@dataclass
class _Decoded:
    edited: np.ndarray | None = None
    output_size: tuple[int, int] | None = None
    detection: Any = None
    decode_ms: float = 0.0
    png_bytes: bytes | None = None   # the provider's own PNG when it is the edit as detected (saved as is)
    error: tuple[str, str] | None = None  # (status, message): exceptions with keyword state do not pickle


def decode_and_detect(image: np.ndarray | PreparedInput, data: bytes | str | None, rgb: np.ndarray | None, *, max_pixels: int,
                      what: str, framing: "Framing | None", marker_config: MarkerConfig,
                      keep_image: bool = True) -> _Decoded:
    """The CPU half of a localization: provider bytes (or base64 text) -> edited image on the input's
    framing -> marker detection. A plain module-level function of picklable arguments, so a server can
    run it in a process pool (the GIL-heavy parts then never stall its event loop). keep_image=False
    returns no edited array when the provider's PNG is that image, and a detection without its
    full-size arrays (registered edit, masks): neither need cross processes.
    `image` may come prepared (`prepare_input`, made while the model call was in flight)."""
    t0 = time.perf_counter()
    try:
        png = None
        if rgb is not None:
            raw = check_input_image(rgb, "provider image")
        else:
            buf = b64decode_strict(data, what) if isinstance(data, str) else (data or b"")
            raw = decode_image(buf, max_pixels=max_pixels, what=what)
            png = buf if buf[:8] == b"\x89PNG\r\n\x1a\n" else None
        edited = unframe(raw, framing, image.rgb if isinstance(image, PreparedInput) else image) if framing is not None else raw
        if framing is not None:
            png = None
        t_det = time.perf_counter()
        det = detect_marker(image, edited, marker_config)
        if not keep_image:
            # the caller reads the outcome and summary only: the full-size evidence arrays (the
            # registered edit, the masks: ~5 MB at 1280x720) need not cross processes (~8 ms here)
            det.registered = det.marker_mask = det.change_mask = det.covered_mask = None
        keep = keep_image or png is None
        return _Decoded(edited if keep else None, (int(raw.shape[1]), int(raw.shape[0])), det, (t_det - t0) * 1e3, png)
    except ProviderError as e:
        return _Decoded(error=(str(e.status), e.message))
    except InputError as e:
        return _Decoded(error=(str(Status.EDITOR_MALFORMED), f"provider output rejected: {e}"))


# ----------------------------------------------------------------------------- the base class
@dataclass
class EditOutput:
    """What a provider call returns: encoded image bytes (or a decoded array) and metadata."""

    image_bytes: bytes | None = None
    image_b64: str | None = None        # decoded in a worker thread with the image (can be tens of MB)
    image_rgb: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)


class EditLocalizer:
    """Base of every image-edit backend. Subclasses set name/settings_cls and implement `_edit`."""

    name: ClassVar[str] = "edit"
    settings_cls: ClassVar[type[BackendSettings]] = BackendSettings
    # where decode + detection run: None = a worker thread (asyncio.to_thread); a server sets a
    # concurrent.futures process pool so many answers at once do not hold its event loop's GIL
    cpu_executor: Any = None

    def __init__(self, settings: BackendSettings | None = None, *, transport: Any = None,
                 marker_config: MarkerConfig | None = None, **overrides: Any):
        self.settings = make_settings(self.settings_cls, settings, overrides)
        self.transport = transport          # tests may inject an httpx transport
        self.marker_config = marker_config or MarkerConfig()
        self.redact = Redactor(self.settings.key())

    @property
    def model_id(self) -> str:
        return self.settings.model

    def _client(self) -> ProviderClient:
        s = self.settings
        return ProviderClient(backend=self.name, deadline=time.monotonic() + s.timeout_s, timeout_s=s.timeout_s, redact=self.redact,
                              key_env=" or ".join(s.key_env_names), max_retries=s.max_retries,
                              backoff_base_s=s.backoff_base_s, backoff_max_s=s.backoff_max_s,
                              max_retry_after_s=s.max_retry_after_s,
                              max_response_bytes=int(s.max_response_mb * (1 << 20)), transport=self.transport)

    async def _edit(self, image_rgb: np.ndarray, prompt: str, pc: ProviderClient,
                    context: dict[str, Any]) -> EditOutput:  # pragma: no cover - abstract
        raise NotImplementedError

    def _framing(self, image_rgb: np.ndarray) -> tuple[np.ndarray, Framing] | None:
        """Override to pad/crop the input to a provider-native size; None = send as is."""
        return None

    def _fail(self, status: Status, message: str, t0: float, **evidence: Any) -> LocalizationResult:
        message = self.redact(message)
        log.warning("%s (%s): %s", self.name, status, message)
        return LocalizationResult(pixel=None, status=status, backend=self.name, model_id=self.model_id,
                                  message=message, timings_ms={"total": (time.perf_counter() - t0) * 1e3},
                                  evidence={k: v for k, v in evidence.items() if v is not None})

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        t0 = time.perf_counter()
        image = check_input_image(image_rgb)
        prompt = edit_prompt(instruction)
        s = self.settings
        timings: dict[str, float] = {}
        meta: dict[str, Any] = {}
        prep = None
        try:
            framed = self._framing(image)
            pc = self._client()
            # what detection derives from the input alone is made while the model answers (~11 ms
            # at 1280x720 off the time from its answer to the marker) - in-process detection only
            prep = self._prepare(image)
            sem = limiter(f"{self.name}|{s.base_url}", s.max_concurrency)
            async with sem:
                t_call = time.perf_counter()
                timings["queue_wait"] = (t_call - t0) * 1e3
                # Safety net only: ProviderClient enforces the deadline itself, with a better message.
                async with asyncio.timeout(s.timeout_s + 5.0):
                    async with pc:
                        out = await self._edit(framed[0] if framed else image, prompt, pc, context)
                timings["provider"] = (time.perf_counter() - t_call) * 1e3
            meta = self._redact_meta(dict(out.meta))
            meta["attempts"] = pc.attempts
            if pc.retries_log:
                meta["retries"] = [{**r, "error": self.redact(r["error"])} for r in pc.retries_log]
            args = (await self._prepared(prep, image), out.image_b64 if out.image_b64 is not None else out.image_bytes,
                    out.image_rgb)
            kw = dict(max_pixels=int(s.max_image_megapixels * 1e6), what=f"{self.name} image data",
                      framing=framed[1] if framed else None, marker_config=self.marker_config)
            if self.cpu_executor is None:
                dec = await asyncio.to_thread(decode_and_detect, *args, **kw)
            else:  # evidence then carries edited_png instead of edited_image where the provider sent a PNG
                dec = await asyncio.get_running_loop().run_in_executor(
                    self.cpu_executor, functools.partial(decode_and_detect, *args, keep_image=False, **kw))
            if dec.error is not None:
                raise ProviderError(Status(dec.error[0]), f"{self.name}: {dec.error[1]}"
                                    if not dec.error[1].startswith(self.name) else dec.error[1])
            edited, det = dec.edited, dec.detection
            meta["output_size"] = list(dec.output_size)
            if framed:
                meta["framing"] = framed[1].to_json()
            timings["decode"] = dec.decode_ms
            timings["detect"] = det.timings_ms.get("total", 0.0)
        except ProviderError as e:
            return self._fail(e.status, e.message, t0, provider_meta=meta or None)
        except TimeoutError:
            return self._fail(Status.EDITOR_TIMEOUT, f"{self.name}: no answer within timeout_s={s.timeout_s:g} s", t0)
        except InputError as e:
            # our own validation of what the provider sent (e.g. an odd array); the caller's input passed above
            return self._fail(Status.EDITOR_MALFORMED, f"{self.name}: provider output rejected: {e}", t0)
        except Exception as e:  # never let a provider's misbehaviour escape as an exception
            if log.isEnabledFor(logging.DEBUG):
                log.debug("%s: unexpected failure: %s", self.name, self.redact(repr(e)))
            return self._fail(Status.EDITOR_ERROR, f"{self.name}: unexpected {type(e).__name__}: {truncate(e, 200)}", t0)
        timings["total"] = (time.perf_counter() - t0) * 1e3
        return LocalizationResult(pixel=det.pixel, status=det.status, backend=self.name, model_id=self.model_id,
                                  message=det.message, timings_ms=timings,
                                  evidence={"detection": det.summary(), "provider_meta": meta, "prompt": prompt,
                                            **({"edited_image": edited} if edited is not None else {}),
                                            **({"edited_png": dec.png_bytes} if dec.png_bytes else {})})

    def _prepare(self, image: np.ndarray) -> asyncio.Future | None:
        """Start preparing the input (a thread). Not with a worker pool (the console): there the
        prepared input would cross processes twice (~4 MB at 1280x720) and the keypoints and corners
        are made for every edit while only re-framed ones use them - measured, +6-27 ms of CPU per
        model job and the API's GET p99 nearer its 50 ms limit, for ~9 ms less from the answer."""
        if self.cpu_executor is not None:
            return None
        fut = asyncio.ensure_future(asyncio.to_thread(prepare_input, image, self.marker_config))
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # read when the call failed first
        return fut

    @staticmethod
    async def _prepared(prep: asyncio.Future | None, image: np.ndarray) -> np.ndarray | PreparedInput:
        """The prepared input, or the image itself when preparing failed (detection then makes what
        it needs on its own: a failure here must not cost the placement)."""
        if prep is None:
            return image
        try:
            return await prep
        except Exception as e:  # never seen; a failure here must not cost the placement
            log.warning("preparing the input for detection failed (%s); detecting without it", truncate(e, 200))
            return image

    def _redact_meta(self, meta: dict[str, Any]) -> dict[str, Any]:
        def walk(v: Any) -> Any:
            if isinstance(v, str):
                return self.redact(v)
            if isinstance(v, dict):
                return {k: walk(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [walk(x) for x in v]
            return v
        return walk(meta)


async def fetch_image_url(pc: ProviderClient, url: Any, what: str = "result image") -> bytes:
    """Download a result image (http(s) or data: URI). No auth header: result hosts are CDNs and
    must never see the provider key."""
    if not isinstance(url, str) or not url:
        raise ProviderError(Status.EDITOR_MALFORMED, f"{pc.backend}: {what} URL is missing")
    if url.startswith("data:"):
        return b64decode_strict(url, what)
    if not url.startswith(("http://", "https://")):
        raise ProviderError(Status.EDITOR_MALFORMED, f"{pc.backend}: {what} URL {truncate(url, 80)!r} is not http(s)")
    return (await pc.request("GET", url, what=f"download of the {what}")).content
