"""The evaluator's wire format: frames of plain data, nothing a learner's types can lie through.

A frame is an 8-byte prefix (two little-endian uint32: header length, payload length), a JSON
header (an object, UTF-8) and a raw payload. Tensors travel as a small description in the
header, {"dtype": "float32", "shape": [2, 3], "offset": 0}, and their values as float64
little-endian bytes in the payload (exact for every float32 and float64 value). No pickle, no
objects: the trusted side rebuilds its own tensors from the numbers.

Stdlib only: the evaluator child loads this file by path, beside `child.py`.
"""

from __future__ import annotations

import json
import os
import select
import struct
import time

PREFIX = struct.Struct("<II")
MAX_HEADER = 256 * 1024           # bytes of JSON header the trusted side accepts
MAX_PAYLOAD = 8 * 1024 * 1024     # bytes of payload (a graded tensor has at most a few values)


class WireError(Exception):
    """A frame that is malformed, oversized, or cut short."""


class WireTimeout(WireError):
    """No complete frame arrived before the deadline."""


def encode(header: dict, payload: bytes = b"") -> bytes:
    data = json.dumps(header, allow_nan=True, separators=(",", ":")).encode("utf-8")
    return PREFIX.pack(len(data), len(payload)) + data + payload


def write_frame(fd: int, header: dict, payload: bytes = b"",
                deadline: float | None = None) -> None:
    """Write one frame. With `deadline` (a time.monotonic() value; `fd` must then be
    non-blocking), a reader that stops reading cannot stall the writer past it."""
    view = memoryview(encode(header, payload))
    while view:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [fd], [], left)[1]:
                raise WireTimeout("the other side stopped reading")
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:
            continue


def _read_exactly(fd: int, count: int, deadline: float | None) -> bytes:
    chunks, got = [], 0
    while got < count:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise WireTimeout("no reply in time")
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                raise WireTimeout("no reply in time")
        chunk = os.read(fd, min(count - got, 1 << 20))
        if not chunk:
            raise WireError("the channel closed" + (" mid-frame" if got else ""))
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def read_frame(fd: int, deadline: float | None = None, max_header: int = MAX_HEADER,
               max_payload: int = MAX_PAYLOAD) -> tuple[dict, bytes]:
    """One frame from `fd`: (header, payload). Raises WireTimeout past `deadline` (a
    time.monotonic() value; None waits for ever) and WireError for anything malformed."""
    head_len, pay_len = PREFIX.unpack(_read_exactly(fd, PREFIX.size, deadline))
    if head_len > max_header or pay_len > max_payload:
        raise WireError(f"an oversized frame ({head_len:,} header and {pay_len:,} payload "
                        "bytes)")
    raw = _read_exactly(fd, head_len, deadline)
    payload = _read_exactly(fd, pay_len, deadline) if pay_len else b""
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:  # nested without end
        raise WireError(f"a frame whose header is not JSON ({type(err).__name__})") from None
    if not isinstance(header, dict):
        raise WireError(f"a frame whose header is a {type(header).__name__}, not an object")
    return header, payload
