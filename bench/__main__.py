"""`python -m bench`: every part's benchmark in turn (see bench/__init__.py)."""

from __future__ import annotations

import argparse
import importlib
import resource
import statistics
import sys
import tempfile

from bench import row, timed

PUBLISHED = {"default": 186.0, "exercise": 60.0}  # the published program on this machine, s
EXERCISE_FLAGS = ["--denoising_steps", "50", "--model_dim", "64", "--num_demos", "30",
                  "--epochs", "150", "--eval_episodes", "10"]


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
    parser.add_argument("--only", choices=["reference", "training", "graders", "predict", "site",
                                           "batch", "draft", "draft_predict", "lerobot",
                                           "startup", "sandbox"])
    args = parser.parse_args()
    parts = {"reference": bench_reference}
    for name in ("training", "graders", "predict", "site", "batch", "draft", "draft_predict",
                 "lerobot", "startup", "sandbox"):
        parts[name] = importlib.import_module(f"bench.{name}").bench
    for name, bench in parts.items():
        if args.only in (None, name):
            print(f"== {name}")
            bench(args.repeats)


if __name__ == "__main__":
    main()
