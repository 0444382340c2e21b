"""Writing a file so that a reader sees the old one or the new one, never half of either.

The project's one atomic writer (standard library only, so the page renderer and the graders use
it without importing torch): the data goes to a temporary sibling in the same folder, is flushed
to disk, and is renamed over the target; an interrupted write leaves no temporary file behind.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def write_bytes_atomic(path: Path, data: bytes, mode: int | None = None) -> None:
    """Replace `path` by `data` in one rename (its folder is created when missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644 if mode is None else mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def create_atomic(path: Path, data: bytes) -> None:
    """Create `path` holding `data`, whole or not at all, only if it does not exist yet: the
    data goes to a temporary sibling, which is then hard-linked into place. The link fails
    with FileExistsError when the file is there, so this is also a lock."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.link(tmp, path)
    finally:
        os.unlink(tmp)


def write_text_atomic(path: Path, text: str) -> None:
    """UTF-8 text with LF line ends, atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, data: Any, *, indent: int | None = 2,
                      sort_keys: bool = False) -> None:
    """`data` as JSON (non-ASCII kept readable) plus a final newline, atomically."""
    text = json.dumps(data, indent=indent, sort_keys=sort_keys, ensure_ascii=False)
    write_text_atomic(path, text + "\n")
