"""`make bench` (`python -m bench [--repeats N] [--only PART]`): speed and memory of the
reference, the graders, the generator and the page, as medians.

Not tests: numbers depend on the (shared, 2-core) machine, so they are printed with the goal
beside each and never asserted in `make test`. One module per part; `__main__` runs them.
"""

from __future__ import annotations

import statistics
import subprocess
import time

from tests import ROOT

__all__ = ["ROOT", "row", "timed"]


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
