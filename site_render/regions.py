"""Named code regions and their fingerprints (the contract in ARCHITECTURE.md, "Contracts").

A region starts at a line `# --- region: NAME ---` and ends at `# --- endregion: NAME ---`.
Regions are flat (no nesting), unique and closed. The fingerprint is the sha256 of the UTF-8
bytes of the lines strictly between the markers, each line ending in "\\n" (CRLF read as LF).
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

START = re.compile(r"# --- region: ([a-z0-9_]+) ---")
END = re.compile(r"# --- endregion: ([a-z0-9_]+) ---")
# Anything that looks like an attempt at a marker; it must then match START or END exactly,
# so a typo (`# -- region core`, `# --- region: Core ---`) is an error rather than plain code.
MARKER_LIKE = re.compile(r"^\s*#\s*-+\s*(end)?region\b", re.IGNORECASE)
SHORT = 10  # hex digits a code panel shows


class RegionError(ValueError):
    """A malformed region layout, located at `path:line`."""

    def __init__(self, path: str, line: int, message: str):
        super().__init__(f"{path}:{line}: {message}" if line else f"{path}: {message}")
        self.path, self.line, self.message = path, line, message


@dataclasses.dataclass(frozen=True)
class Region:
    name: str
    start: int  # 1-based line of the start marker
    end: int    # 1-based line of the end marker
    body: str   # the lines strictly between the markers, each ending in "\n"

    @property
    def sha256(self) -> str:
        return fingerprint(self.body)

    @property
    def first_line(self) -> int:
        return self.start + 1

    @property
    def last_line(self) -> int:
        return self.end - 1


def fingerprint(body: str) -> str:
    return hashlib.sha256(body.encode("utf-8")).hexdigest()


def split_lines(text: str) -> list[str]:
    """Lines without terminators. Only "\\n" and "\\r\\n" end a line (str.splitlines would also
    split on form feeds and U+2028, which would change what the fingerprint covers)."""
    lines = text.replace("\r\n", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the text ended with a newline
    return lines


def parse_regions(text: str, path: str = "<text>") -> list[Region]:
    """All regions of `text`, in file order; RegionError names the first problem."""
    regions: list[Region] = []
    seen: dict[str, int] = {}
    open_name, open_line, body = None, 0, []
    for number, raw in enumerate(split_lines(text), start=1):
        line = raw.rstrip()
        start, end = START.fullmatch(line), END.fullmatch(line)
        if not (start or end):
            if MARKER_LIKE.match(line):
                raise RegionError(path, number, f"malformed region marker {line.strip()!r}: "
                                  "write '# --- region: NAME ---' or '# --- endregion: NAME ---' "
                                  "at the start of the line (NAME: lowercase letters, digits, _)")
            if open_name is not None:
                body.append(raw + "\n")
            continue
        if start:
            name = start.group(1)
            if open_name is not None:
                raise RegionError(path, number, f"region {name!r} starts inside region "
                                  f"{open_name!r} (opened at line {open_line}): regions are flat, "
                                  f"close {open_name!r} first")
            if name in seen:
                raise RegionError(path, number, f"duplicate region {name!r} "
                                  f"(first opened at line {seen[name]})")
            seen[name] = number
            open_name, open_line, body = name, number, []
        else:
            name = end.group(1)
            if open_name is None:
                raise RegionError(path, number, f"endregion {name!r} without an open region")
            if name != open_name:
                raise RegionError(path, number, f"endregion {name!r} closes region {open_name!r} "
                                  f"(opened at line {open_line}): the names must match")
            regions.append(Region(open_name, open_line, number, "".join(body)))
            open_name = None
    if open_name is not None:
        raise RegionError(path, open_line, f"region {open_name!r} is never closed: add "
                          f"'# --- endregion: {open_name} ---'")
    return regions


def read_regions(file: Path, display: str | None = None) -> list[Region]:
    """Regions of a file; `display` is the path used in messages (repo-relative)."""
    display = display or str(file)
    try:
        text = file.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise RegionError(display, 0, "file not found") from None
    except UnicodeDecodeError as err:
        raise RegionError(display, 0, f"not UTF-8 ({err.reason} at byte {err.start})") from None
    return parse_regions(text, display)
