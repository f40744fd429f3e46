"""Length-prefixed frames: a 4-byte little-endian payload length, then the payload (UTF-8 JSON).

Used on the server's own descriptors (never fd 1: Bullet's C++ layer prints there)."""
from __future__ import annotations

import json
import os
import struct

PROTOCOL_VERSION = 1
MAX_FRAME = 64 * 1024 * 1024


class ProtocolError(Exception):
    pass


class Channel:
    def __init__(self, fd_in: int, fd_out: int):
        self.fd_in = fd_in
        self.fd_out = fd_out

    def _read_exact(self, n: int) -> bytes | None:
        chunks = []
        while n > 0:
            b = os.read(self.fd_in, n)
            if not b:
                if chunks:
                    raise ProtocolError("peer closed the channel in the middle of a frame")
                return None
            chunks.append(b)
            n -= len(b)
        return b"".join(chunks)

    def recv(self) -> dict | None:
        """The next message, or None when the peer closed the channel."""
        head = self._read_exact(4)
        if head is None:
            return None
        (n,) = struct.unpack("<I", head)
        if n > MAX_FRAME:
            raise ProtocolError(f"frame of {n} bytes exceeds {MAX_FRAME}")
        body = self._read_exact(n) if n else b""
        if body is None:
            raise ProtocolError("peer closed the channel in the middle of a frame")
        try:
            msg = json.loads(body)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ProtocolError(f"frame is not JSON: {e}") from None
        if not isinstance(msg, dict):
            raise ProtocolError("frame is not a JSON object")
        return msg

    def send(self, msg: dict, allow_nan: bool = False) -> None:
        """Raises ValueError for a NaN/inf unless allow_nan (tests use it to send bad commands)."""
        body = json.dumps(msg, separators=(",", ":"), allow_nan=allow_nan).encode()
        data = struct.pack("<I", len(body)) + body
        view = memoryview(data)
        while view:
            n = os.write(self.fd_out, view)
            view = view[n:]
