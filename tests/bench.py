"""`make bench`: speed and memory of the reference, the graders and the page, as medians.

Not a test: numbers depend on the (shared, 2-core) machine, so they are printed, with the goal
beside each, and never asserted in `make test`.
Run: python -m tests.bench [--repeats N] [--only PART]
"""

from __future__ import annotations

import argparse
import importlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = {"default": 186.0, "exercise": 60.0}  # the published program on this machine, s
EXERCISE_FLAGS = ["--denoising_steps", "50", "--model_dim", "64", "--num_demos", "30",
                  "--epochs", "150", "--eval_episodes", "10"]


def timed(cmd: list[str], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return times


def row(name: str, times: list[float], goal: float | None = None, note: str = "") -> None:
    med = statistics.median(times)
    verdict = "" if goal is None else ("ok" if med <= goal else "OVER")
    goal_text = "" if goal is None else f"<= {goal:g} s"
    print(f"{name:<34} median {med:7.2f} s  (n={len(times)}, min {min(times):.2f})  "
          f"{goal_text:<10} {verdict:<4} {note}", flush=True)


def bench_reference(repeats: int) -> None:
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        row("import reference.diffusion", timed([py, "-c", "import reference.diffusion"],
                                                 max(repeats, 5)), 2.0)
        toy = [py, "reference/diffusion.py", "--toy-only", "--out", f"{tmp}/toy"]
        row("diffusion.py --toy-only", timed(toy, repeats), 8.0)
        ex = [py, "reference/diffusion.py", *EXERCISE_FLAGS, "--out", f"{tmp}/ex"]
        times = timed(ex, repeats)
        ratio = PUBLISHED["exercise"] / statistics.median(times)
        row("exercise config (full run)", times, PUBLISHED["exercise"] / 6,
            f"{ratio:.1f}x faster than published (goal >= 6x)")
        full = [py, "reference/diffusion.py", "--seed", "0", "--out", f"{tmp}/full"]
        times = timed(full, repeats)
        ratio = PUBLISHED["default"] / statistics.median(times)
        row("default full run", times, 45.0, f"{ratio:.1f}x faster than published")
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"{'peak memory of any run above':<34} {peak_mb:7.0f} MB  goal < 2048 MB  "
          f"{'ok' if peak_mb < 2048 else 'OVER'}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=["reference", "graders", "predict", "site", "batch",
                                           "draft"])
    args = parser.parse_args()
    parts = {"reference": bench_reference}
    for name in ("graders", "predict", "site", "batch", "draft"):  # each part's own benchmark
        try:
            parts[name] = importlib.import_module(f"tests.bench_{name}").bench
        except ModuleNotFoundError:
            print(f"(no tests/bench_{name}.py yet)")
    for name, bench in parts.items():
        if args.only in (None, name):
            print(f"== {name}")
            bench(args.repeats)


if __name__ == "__main__":
    main()
