"""Text that comes from the evaluator child, made safe to show (graders/evaluator/).

Every text the child sends (a learner's print, an exception's message, its stderr) reaches a
report through `escaped`: a learner's print or error message cannot clear a terminal, move its
cursor or reorder what an instructor reads. `received` bounds and escapes a field of a frame;
`quoted_after_first` keeps a learner's further lines from passing for lines of the report.
"""

from __future__ import annotations

import unicodedata
from typing import Any

from graders.results import quote_learner_output


def received(value: Any, limit: int) -> str:
    """A text field of the child's frame, escaped and at most `limit` characters ('' when it
    is no string)."""
    return escaped(value[:limit])[:limit] if isinstance(value, str) else ""  # still bounded


def quoted_after_first(text: str) -> str:
    """A message that holds the learner's words (an exception's text): its first line goes on
    the report's own line after what it describes; any further line is quoted as learner
    output, so none of them can pass for a line of the report."""
    first, _, rest = text.partition("\n")
    return f"{first}\n{quote_learner_output(rest)}" if rest else first


def last_output(tail: str) -> str:
    """The child's last stderr lines, quoted, for a message saying that it died."""
    return f"\nLast output:\n{quote_learner_output(tail)}" if tail else ""


def escaped(text: str) -> str:
    """`text` with each control, format or line-separator character other than a newline or
    a tab written out as its escape (ESC as \\x1b, a right-to-left override as \\u202e; a
    CRLF line end is a newline)."""
    if text.isprintable():
        return text
    return "".join(ch if ch in "\n\t" or not _hidden(ch) else
                   f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else
                   f"\\u{ord(ch):04x}" if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}"
                   for ch in text.replace("\r\n", "\n"))


def _hidden(ch: str) -> bool:
    category = unicodedata.category(ch)
    return category[0] == "C" or category in ("Zl", "Zp")
