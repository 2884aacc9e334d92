"""The request envelope the self-hosted model servers share (scripts/serve_diffusers_editor.py,
scripts/serve_sam.py; not the console's API): an optional bearer key, a size cap read before and
after the body, a JSON body, and a base64 PNG/JPEG image under a pixel cap. Errors are the servers'
contract: a status and JSON {"error": message}."""
from __future__ import annotations

import base64
import binascii
import io
import json
from typing import Any

MAX_REQUEST_BYTES = 40 << 20
MAX_INPUT_PIXELS = 16_000_000


class Refused(Exception):
    """A request the server answers with `status` and {"error": message}."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def error(status: int, msg: str):
    from starlette.responses import JSONResponse
    return JSONResponse({"error": msg}, status_code=status)


async def on_refused(request, exc: Refused):
    """The Starlette exception handler that turns a Refused into its answer."""
    return error(exc.status, exc.message)


async def read_json(request, api_key: str | None, max_request_bytes: int, shape: str) -> Any:
    """The authorised request's JSON body; `shape` names what the 400 for a non-JSON body asks for."""
    if api_key and request.headers.get("authorization") != f"Bearer {api_key}":
        raise Refused(401, "missing or wrong bearer token")
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > max_request_bytes:
        raise Refused(413, f"request over {max_request_bytes >> 20} MB")
    raw = await request.body()
    if len(raw) > max_request_bytes:
        raise Refused(413, f"request over {max_request_bytes >> 20} MB")
    try:
        return json.loads(raw)
    except ValueError:
        raise Refused(400, f"body must be JSON {shape}") from None


def decode_image(b64: Any, max_pixels: int = MAX_INPUT_PIXELS):
    """A base64 PNG/JPEG as an RGB PIL image (decoded here, so a broken file is a 400, not a 500)."""
    from PIL import Image, UnidentifiedImageError
    try:
        img = Image.open(io.BytesIO(base64.b64decode(str(b64), validate=True)))
        if img.size[0] * img.size[1] > max_pixels:
            raise Refused(413, f"image {img.size[0]}x{img.size[1]} is over {max_pixels / 1e6:.0f} MP")
        return img.convert("RGB")
    except (binascii.Error, ValueError, UnidentifiedImageError, OSError):
        raise Refused(400, "image must be a base64 PNG or JPEG") from None
