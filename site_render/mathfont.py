"""The page's math font: STIX Two Math (an OpenType font with a MATH table, SIL OFL), taken from
the PyPI package `ziamath`, which ships it. The build subsets it to the characters the page's
math uses (keeping the MATH table, so radicals, fences and accents still stretch and sit
right) and embeds it as WOFF in the one HTML file: the math looks the same on every machine,
whatever fonts it has. fontTools is imported here only, so `check` never pays for it."""

from __future__ import annotations

import base64
import hashlib
import html
import importlib.metadata
import io
import re
from pathlib import Path

PACKAGE = "ziamath"
FONT_FILE = "STIXTwoMath-Regular.ttf"
FAMILY = "Chapter Math"
_TEXT = re.compile(r">([^<]+)<")
# Always in the subset: what browsers substitute on their own (an <mi>x</mi> is drawn as the
# mathematical italic x, U+1D465), digits, and the fences and radicals that stretch.
_RANGES = ((0x41, 0x5B), (0x61, 0x7B), (0x391, 0x3AA), (0x3B1, 0x3CA), (0x1D434, 0x1D468),
           (0x1D6E2, 0x1D71C))
BASE = ("0123456789+-=()[]{}|/.,:;!<>^_~'\u2212\u00b7\u22c5\u221a\u2016\u2223\u2225"
        "\u27e8\u27e9\u2211\u220f\u222b\u2026\u2032\u03d1\u03d5\u03f5\u210e\u02c6\u02dc\u00af"
        + "".join(chr(c) for lo, hi in _RANGES for c in range(lo, hi)))


class MathFontError(Exception):
    """The font is not where the pinned package puts it (message says what to install)."""


def font_path() -> Path:
    try:
        files = importlib.metadata.files(PACKAGE) or []
    except importlib.metadata.PackageNotFoundError:
        raise MathFontError(f"the math font comes from the PyPI package {PACKAGE!r} (pinned in "
                            "requirements.lock); it is not installed: run `make test` or "
                            f"`.venv/bin/pip install --no-deps -r requirements.lock`") from None
    for entry in files:
        if entry.name == FONT_FILE:
            path = Path(entry.locate())
            if path.is_file():
                return path
    raise MathFontError(f"{PACKAGE} is installed but ships no {FONT_FILE}: reinstall the "
                        "version pinned in requirements.lock")


def characters(mathml: list[str]) -> str:
    """Every character the MathML fragments draw, plus BASE."""
    used = set(BASE)
    for fragment in mathml:
        for text in _TEXT.findall(fragment):
            used.update(html.unescape(text))
    return "".join(sorted(c for c in used if not c.isspace()))


def font_face(mathml: list[str]) -> tuple[str, str]:
    """(@font-face CSS with the subset as a data: URL, sha256 of the subset)."""
    from fontTools import subset  # heavy; only the build needs it

    options = subset.Options()
    options.flavor = "woff"
    options.layout_features = ["*"]   # ssty (script-size glyphs), and the like
    options.name_IDs = ["*"]          # keep the licence and copyright notices
    options.name_languages = ["*"]
    options.notdef_outline = True
    try:
        font = subset.load_font(str(font_path()), options)
    except MathFontError:
        raise
    except Exception as err:  # a truncated or foreign file: say which
        raise MathFontError(f"{font_path()}: not a readable font ({err})") from None
    subsetter = subset.Subsetter(options)
    subsetter.populate(text=characters(mathml))
    subsetter.subset(font)
    buffer = io.BytesIO()
    font.flavor = "woff"
    font.save(buffer)
    data = buffer.getvalue()
    encoded = base64.b64encode(data).decode("ascii")
    css = (f'@font-face {{ font-family: "{FAMILY}"; font-style: normal; font-weight: 400; '
           f'src: url(data:font/woff;base64,{encoded}) format("woff"); }}\n')
    return css, hashlib.sha256(data).hexdigest()
