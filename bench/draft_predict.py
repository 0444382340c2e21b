"""`make bench` part: `python -m graders draft predict` for one knob from an empty run cache
(5 seeds x the base and the knob: 10 reference runs, two at a time). Goal: <= 180 s on the
2-core machine (issue 14). Also, once, every knob (no goal: the catalogue grows).

Not collected by pytest. Run alone: python -m bench --only draft_predict [--repeats N]
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import ROOT, row

GOAL_ONE_KNOB_S = 180.0
KNOB = "wrong_schedule"  # its runs cost what a base run costs (narrow is cheaper, wide dearer)


def one_run(knob: str | None) -> float:
    """Seconds for one dry run into a fresh root (its own exercises/ copy and run cache)."""
    with tempfile.TemporaryDirectory(prefix="z2r-bench-draft-") as tmp:
        shutil.copytree(ROOT / "exercises", Path(tmp) / "exercises",
                        ignore=shutil.ignore_patterns("__pycache__"))
        cmd = [sys.executable, "-m", "graders", "--root", tmp, "draft", "predict", "--dry-run"]
        cmd += ["--knob", knob] if knob else []
        t0 = time.perf_counter()
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if done.returncode not in (0, 1):
            raise SystemExit(f"draft predict failed:\n{done.stderr[-2000:]}")
        return seconds


def bench(repeats: int) -> None:
    row(f"draft predict --knob {KNOB}", [one_run(KNOB) for _ in range(repeats)],
        GOAL_ONE_KNOB_S, "10 toy runs, fresh cache")
    row("draft predict (every knob, once)", [one_run(None)], None, "no goal")


if __name__ == "__main__":
    bench(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
