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


def _flushed_sibling(path: Path, data: bytes, mode: int | None) -> str:
    """A temporary file beside `path` holding `data`, on disk (the caller renames or links it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644 if mode is None else mode)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def write_bytes_atomic(path: Path, data: bytes, mode: int | None = None) -> None:
    """Replace `path` by `data` in one rename (its folder is created when missing)."""
    tmp = _flushed_sibling(Path(path), data, mode)
    try:
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def create_atomic(path: Path, data: bytes) -> None:
    """Create `path` holding `data`, whole or not at all, only if it does not exist yet: the
    temporary sibling is hard-linked into place. The link fails with FileExistsError when the
    file is there, so this is also a lock."""
    tmp = _flushed_sibling(Path(path), data, None)
    try:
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
