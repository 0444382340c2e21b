"""Benchmark of the learner's loop: `pytest -k ex3` and `pytest -k ex4` wall time (medians).

Each run is a fresh subprocess, as a learner types it: `python -m pytest -k exN` at the
repository root. Two situations per exercise: the shipped stub (the first run a learner makes:
for ex3 the seeded bug is found and shrunk, for ex4 it stops at NotImplementedError) and the
solved file (every property runs all its examples), graded in a scratch copy of the exercise
folder so the learner's files are never touched. Goal: median <= 2.5 s on the 2-core
reference machine, of which `import torch` alone is ~1.6-1.9 s.

PYTHONDONTWRITEBYTECODE is removed from the children's environment: with it set, pytest
re-rewrites Hypothesis's modules (registered as a pytest plugin) on every run, ~0.6 s that a
learner's normal Python never pays. One unmeasured warm-up run per situation fills the caches.
Each run is paired with a bare `python -c "import torch"` taken just before it, and the ratio
quoted is the median of the pairs' ratios: the machine is shared, and a slow spell that falls
on one block of runs and not on another would otherwise move the ratio by 0.1x or more.

Not a test (no timing assertion): run with `python -m bench --only graders` or
`python -m bench.graders [--repeats N]`.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import ROOT

GOAL_S = 2.5
RATIO_GOAL = 1.25   # the stub's run against a bare torch import, measured in the same run
SOLUTIONS = {ex: f"exercises/solutions/{ex}/solution.py" for ex in ("ex3", "ex4")}


def _env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _scratch_root(tmp: Path) -> Path:
    """A root where the exercises are solved: real graders and reference, copied exercises."""
    root = tmp / "solved"
    root.mkdir()
    for name in ("graders", "reference", "conftest.py", "pyproject.toml"):
        (root / name).symlink_to(ROOT / name)
    shutil.copytree(ROOT / "exercises", root / "exercises")
    for exercise, solution in SOLUTIONS.items():
        target = next((root / "exercises").glob(f"*/{exercise}_*.py"))
        text = target.read_text(encoding="utf-8")
        head = text[:text.index("\ndef ")]  # keep the metadata, replace the function
        body = (ROOT / solution).read_text(encoding="utf-8")
        body = body[body.index("\ndef "):]
        target.write_text(head + "\n" + body, encoding="utf-8")
    return root


def _timed(cmd: list[str], cwd: Path) -> tuple[float, int]:
    start = time.perf_counter()
    code = subprocess.run(cmd, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL).returncode
    return time.perf_counter() - start, code


TORCH = [sys.executable, "-c", "import torch"]


def paired_runs(cwd: Path, exercise: str, repeats: int) -> tuple[list[float], list[float], int]:
    """`pytest -k EXERCISE` in `cwd` and a bare torch import, taken in turns (a busy spell of
    the shared machine slows both of a pair): (pytest times, torch times, last exit code).
    The first pair warms the bytecode caches and is not counted."""
    cmd = [sys.executable, "-m", "pytest", "-k", exercise]
    times, floors, code = [], [], 0
    for i in range(repeats + 1):
        floor, _ = _timed(TORCH, ROOT)
        took, code = _timed(cmd, cwd)
        if i:
            times.append(took)
            floors.append(floor)
    return times, floors, code


def bench(repeats: int = 5) -> list[tuple[str, float]]:
    """Print one row per situation; return (label, median seconds). Beside each row, the
    median over its pairs of (its time / the bare torch import taken just before it); goal
    for the stubs: <= RATIO_GOAL. A busy or slow machine changes the ratio far less than
    the seconds."""
    repeats = max(repeats, 5)
    rows, all_floors = [], []
    with tempfile.TemporaryDirectory(prefix="z2r-bench-graders-") as tmp:
        solved = _scratch_root(Path(tmp))
        for exercise in ("ex3", "ex4"):
            for label, cwd, want in (("stub", ROOT, 1), ("solved", solved, 0)):
                times, floors, code = paired_runs(cwd, exercise, repeats)
                all_floors += floors
                med = statistics.median(times)
                ratio = statistics.median(t / f for t, f in zip(times, floors, strict=True))
                verdict = "ok" if med <= GOAL_S else "OVER"
                note = "" if code == want else f"  (exit {code}, expected {want}!)"
                note += f"  {ratio:.2f}x torch import"
                if label == "stub":
                    note += f" (goal <= {RATIO_GOAL:g}x: {'ok' if ratio <= RATIO_GOAL else 'OVER'})"
                name = f"pytest -k {exercise} ({label})"
                print(f"{name:<34} median {med:7.2f} s  (n={len(times)}, min {min(times):.2f}, "
                      f"max {max(times):.2f})  <= {GOAL_S:g} s  {verdict}{note}", flush=True)
                rows.append((name, med))
    label = 'python -c "import torch"'
    print(f"{label:<34} median {statistics.median(all_floors):7.2f} s  (n={len(all_floors)}, "
          "one before each run above)", flush=True)
    return rows


bench_graders = bench


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    bench(parser.parse_args().repeats)
