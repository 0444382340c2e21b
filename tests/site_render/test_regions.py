"""Region markers and fingerprints (the contract in ARCHITECTURE.md), independent of the real
file's hashes."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

from site_render.regions import RegionError, parse_regions, read_regions
from tests import ROOT

GOOD = """\
header line
# --- region: alpha ---
a = 1
  indented = "kept as is"   
# --- endregion: alpha ---
between
# --- region: beta_2 ---
# --- endregion: beta_2 ---
# --- region: gamma ---
x = "<tag> & </script>"
# --- endregion: gamma ---
"""


def sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def test_regions_are_found_in_order_with_lines_and_bodies():
    regions = parse_regions(GOOD, "good.py")
    assert [r.name for r in regions] == ["alpha", "beta_2", "gamma"]
    alpha = regions[0]
    assert (alpha.start, alpha.end, alpha.first_line, alpha.last_line) == (2, 5, 3, 4)
    # Trailing whitespace inside a region is part of the code and of its fingerprint.
    assert alpha.body == 'a = 1\n  indented = "kept as is"   \n'
    assert alpha.sha256 == sha('a = 1\n  indented = "kept as is"   \n')
    assert regions[1].body == "" and regions[1].sha256 == hashlib.sha256(b"").hexdigest()
    assert regions[2].body == 'x = "<tag> & </script>"\n'


def test_crlf_reads_as_lf_and_gives_the_same_fingerprints():
    lf = parse_regions(GOOD)
    crlf = parse_regions(GOOD.replace("\n", "\r\n"))
    mixed = parse_regions(GOOD.replace("a = 1\n", "a = 1\r\n"))
    assert [r.sha256 for r in crlf] == [r.sha256 for r in lf] == [r.sha256 for r in mixed]
    assert "\r" not in crlf[0].body


def test_a_missing_final_newline_does_not_change_the_fingerprint():
    assert [r.sha256 for r in parse_regions(GOOD.rstrip("\n"))] == \
        [r.sha256 for r in parse_regions(GOOD)]


def test_only_newlines_end_lines_a_form_feed_stays_inside_the_line():
    text = "# --- region: ff ---\na\x0cb\u2028c\n# --- endregion: ff ---\n"
    (region,) = parse_regions(text)
    assert region.body == "a\x0cb\u2028c\n"


@pytest.mark.parametrize("text, line, fragment", [
    ("# --- region: a ---\nx\n", 1, "region 'a' is never closed"),
    ("# --- region: a ---\n# --- region: b ---\n# --- endregion: b ---\n# --- endregion: a ---\n",
     2, "starts inside region 'a'"),
    ("# --- region: a ---\n# --- endregion: a ---\n# --- region: a ---\n# --- endregion: a ---\n",
     3, "duplicate region 'a' (first opened at line 1)"),
    ("x\n# --- endregion: a ---\n", 2, "endregion 'a' without an open region"),
    ("# --- region: a ---\n# --- endregion: b ---\n", 2, "closes region 'a'"),
    ("# --- region: Core ---\n# --- endregion: Core ---\n", 1, "malformed region marker"),
    ("# --- region core ---\n", 1, "malformed region marker"),
    ("# -- region: a --\n", 1, "malformed region marker"),
    ("#--- endregion: a ---\n", 1, "malformed region marker"),
    ("    # --- region: a ---\n", 1, "malformed region marker"),
    ("# --- region: a --- trailing words\n", 1, "malformed region marker"),
])
def test_malformed_layouts_name_file_and_line(text, line, fragment):
    with pytest.raises(RegionError) as caught:
        parse_regions(text, "scratch/file.py")
    assert caught.value.line == line
    assert str(caught.value).startswith(f"scratch/file.py:{line}: ")
    assert fragment in str(caught.value)


def test_malformed_markers_are_caught_with_crlf_too():
    with pytest.raises(RegionError, match=r"f.py:2: .*never closed|f.py:1: .*never closed"):
        parse_regions("# --- region: a ---\r\nx\r\n", "f.py")


def test_trailing_whitespace_after_a_marker_is_tolerated():
    (region,) = parse_regions("# --- region: a ---  \nx\n# --- endregion: a ---\t\n")
    assert region.body == "x\n"


def test_unreadable_files_get_a_clear_message(tmp_path):
    with pytest.raises(RegionError, match="missing.py: file not found"):
        read_regions(tmp_path / "missing.py", "missing.py")
    bad = tmp_path / "latin1.py"
    bad.write_bytes(b"# --- region: a ---\n\xe9\n# --- endregion: a ---\n")
    with pytest.raises(RegionError, match="latin1.py: not UTF-8"):
        read_regions(bad, "latin1.py")


def independent_fingerprints(path: Path) -> dict[str, str]:
    """Recompute the contract from scratch: bytes, regex over whole lines, hashlib."""
    data = path.read_bytes().replace(b"\r\n", b"\n")
    out = {}
    pattern = re.compile(rb"^# --- region: ([a-z0-9_]+) ---\n(.*?)^# --- endregion: \1 ---$",
                         re.M | re.S)
    for match in pattern.finditer(data):
        out[match.group(1).decode()] = hashlib.sha256(match.group(2)).hexdigest()
    return out


def test_fingerprints_of_the_reference_file_match_an_independent_recomputation():
    path = ROOT / "reference" / "diffusion.py"
    ours = {r.name: r.sha256 for r in read_regions(path)}
    assert ours == independent_fingerprints(path)
    assert list(ours) == ["setup", "core", "toy", "data", "train", "eval", "report"]
