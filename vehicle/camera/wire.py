"""The camera's local wire format (simulated vehicle -> consumer, 127.0.0.1 TCP).

One message: MAGIC (4 bytes), header length and payload length (big-endian uint32 each), a JSON
header, the payload. A frame's header carries t_s (vehicle clock), seq, width, height, intrinsics;
its payload is the colour (uint8 HxWx3) then the depth (little-endian float32 HxW, metres). An
error message has {"error": ...} and no payload. The consumer asks with one request byte."""
from __future__ import annotations

import json
import socket
import struct

import numpy as np

from pipeline.geometry import CameraIntrinsics

from .base import CameraError, CameraFrame

MAGIC = b"RGBD"
_HEAD = struct.Struct(">4sII")
GRAB = b"G"
MAX_PAYLOAD = 64 << 20   # 4K RGB-D is ~58 MB: anything larger is a broken stream


def encode_frame(frame: CameraFrame) -> bytes:
    h, w = frame.depth_m.shape
    head = {"t_s": frame.t_s, "seq": frame.seq, "width": w, "height": h, "source": frame.source,
            "intrinsics": frame.intrinsics.to_dict(), "meta": frame.meta}
    payload = np.ascontiguousarray(frame.color, np.uint8).tobytes() + \
        np.ascontiguousarray(frame.depth_m, "<f4").tobytes()
    hb = json.dumps(head).encode()
    return _HEAD.pack(MAGIC, len(hb), len(payload)) + hb + payload


def encode_error(message: str) -> bytes:
    hb = json.dumps({"error": message}).encode()
    return _HEAD.pack(MAGIC, len(hb), 0) + hb


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray(n)
    view, got = memoryview(buf), 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            raise CameraError("the camera closed the connection mid-message (the simulated vehicle stopped?)")
        got += k
    return bytes(buf)


def read_frame(sock: socket.socket) -> CameraFrame:
    magic, hlen, plen = _HEAD.unpack(_recv_exact(sock, _HEAD.size))
    if magic != MAGIC or hlen > 1 << 20 or plen > MAX_PAYLOAD:
        raise CameraError(f"not a camera stream (magic {magic!r}, header {hlen} B, payload {plen} B): wrong port?")
    head = json.loads(_recv_exact(sock, hlen))
    if "error" in head:
        raise CameraError(f"the camera refused: {head['error']}")
    w, h = int(head["width"]), int(head["height"])
    if plen != w * h * 7:
        raise CameraError(f"frame {head.get('seq')}: payload {plen} B does not fit {w}x{h} RGB + float32 depth")
    payload = _recv_exact(sock, plen)
    color = np.frombuffer(payload, np.uint8, w * h * 3).reshape(h, w, 3)
    depth = np.frombuffer(payload, "<f4", w * h, offset=w * h * 3).reshape(h, w).astype(np.float32)
    return CameraFrame(color, depth, CameraIntrinsics.from_dict(head["intrinsics"]), float(head["t_s"]),
                       int(head["seq"]), head.get("source", ""), head.get("meta", {}))
