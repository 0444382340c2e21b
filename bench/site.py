"""Benchmarks for the chapter page (not collected by pytest; `make bench` calls these).

    python -m bench.site      # prints median wall-clock of build and check

Each measurement runs the command as CI does, in a fresh interpreter, so import time counts.
Goals on the 2-core CI machine kind: build at most 3 s, check at most 1 s."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time

from bench import ROOT

GOALS = {"build": 3.0, "check": 1.0}


def _median_seconds(argv: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        # check exits 1 on drift; the time still counts, the exit code is not the benchmark's
        subprocess.run([sys.executable, "-m", "site_render", *argv], cwd=ROOT,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_build(repeats: int = 7) -> float:
    """Median seconds of `python -m site_render build` into a temporary folder."""
    with tempfile.TemporaryDirectory() as out:
        return _median_seconds(["build", "--out", out], repeats)


def bench_check(repeats: int = 7) -> float:
    """Median seconds of `python -m site_render check`."""
    return _median_seconds(["check"], repeats)


def bench(repeats: int = 7) -> None:
    """The `make bench` entry: one row per command, medians of at least 7 runs."""
    for name, measure in (("build", bench_build), ("check", bench_check)):
        seconds = measure(max(repeats, 7))
        verdict = "ok" if seconds <= GOALS[name] else "OVER"
        print(f"{'site_render ' + name:<34} median {seconds:7.2f} s  (n={max(repeats, 7)})  "
              f"<= {GOALS[name]:g} s   {verdict}", flush=True)


def main() -> int:
    results = {"build": bench_build(), "check": bench_check()}
    ok = True
    for name, seconds in results.items():
        verdict = "ok" if seconds <= GOALS[name] else "OVER GOAL"
        ok &= seconds <= GOALS[name]
        print(f"site_render {name}: median {seconds:.2f} s (goal {GOALS[name]:.0f} s) {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
