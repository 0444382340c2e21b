"""`make bench` part: the exercise generator. Goal: `python -m graders draft bughunt` for the
`core` region (every mutant measured, the default number of candidates written) <= 300 s on
the 2-core machine.

Each repeat runs in a fresh scratch copy of the repository (the working tree's reference,
graders and exercises; the drafted files land there, never in this checkout). The wall time
counts everything a user waits for: the evaluators' starts, the kill, the toy runs at every
seed, and the writing with its re-measured kill matrices. It depends on the machine's load:
the toy runs are most of it, two at a time.

Not collected by pytest. Run alone: python -m bench --only draft [--repeats N]
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import ROOT, row

GOAL_S = 300.0
COPIED = ("graders", "reference", "exercises", "chapter", "site_render", "conftest.py",
          "pyproject.toml")


def scratch_copy(base: Path) -> Path:
    repo = base / "repo"
    repo.mkdir()
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__"))
        elif src.exists():
            shutil.copy2(src, repo / name)
    return repo


def bench(repeats: int = 1) -> list[float]:
    """One run whatever `repeats` says: a run is minutes, and its spread is the machine's."""
    times = []
    written = ""
    for _ in range(1):
        with tempfile.TemporaryDirectory(prefix="z2r-bench-draft-") as tmp:
            repo = scratch_copy(Path(tmp))
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "graders", "draft", "bughunt"],
                                  cwd=repo, capture_output=True, text=True)
            times.append(time.perf_counter() - start)
            found = re.search(r"^Wrote: (.*)$", done.stdout, re.MULTILINE)
            written = found.group(1) if found else f"exit {done.returncode}"
    row("draft bughunt (core)", times, GOAL_S, _short(written))
    return times


def _short(text: str) -> str:
    ids = re.findall(r"\bex\d+\b", text)
    return f"wrote {len(ids)}: {', '.join(ids)}" if ids else text[:60]


if __name__ == "__main__":
    bench(1)
