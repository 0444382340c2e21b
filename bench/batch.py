"""Benchmark of batch grading: `python -m graders grade-dir` on a synthetic class (medians).

The class mixes what a real one holds: correct and wrong implementations (the stored variants),
partial and empty submissions, syntax errors, the untouched stub, crashes (os._exit, a
segfault), a pure-Python hang (stopped by the per-call limit), one hard hang that blocks the
alarm (stopped by the per-job timeout, default 30 s), and prediction records that are settled,
unsettled, corrupt or hand-edited. Goal: 100 submissions in at most 120 s on the 2-core machine.

Not a test (no timing assertion): `python -m bench --only batch` or
`python -m bench.batch [--repeats N] [--count N]`. The class itself is tests/graders/classroom.py.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import ROOT
from tests.graders.classroom import make_class

GOAL_S = 120.0


def bench(repeats: int = 3, count: int = 100) -> list[float]:
    """Print the median wall time of grade-dir on `count` synthetic submissions."""
    times = []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="z2r-bench-batch-") as tmp:
        klass = Path(tmp) / "class"
        make_class(klass, count)
        for _ in range(repeats):
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "graders", "grade-dir", str(klass),
                                   "--json", f"{tmp}/results.json"], cwd=ROOT,
                                  capture_output=True, text=True)
            times.append(time.perf_counter() - start)
            if proc.returncode not in (0, 1):
                print(f"grade-dir failed (exit {proc.returncode}): {proc.stderr[-800:]}")
                return times
    med = statistics.median(times)
    verdict = "ok" if count != 100 or med <= GOAL_S else "OVER"
    name = f"grade-dir, {count} submissions"
    print(f"{name:<34} median {med:7.2f} s  (n={len(times)}, min {min(times):.2f}, max "
          f"{max(times):.2f})  <= {GOAL_S:g} s  {verdict}  (load before: {load:.2f}, "
          f"{os.cpu_count()} cores)", flush=True)
    return times


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--count", type=int, default=100)
    args = parser.parse_args()
    bench(args.repeats, args.count)
