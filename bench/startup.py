"""Benchmark of what a process costs before it does any work: CPU seconds (user + system,
medians), as ratios of a bare `import torch` (then `os._exit`, so no teardown) measured
beside them on the same machine.

Most of `make test`'s CPU, and a good part of every learner's `check` and every class's
grading, is Python processes importing torch (1.3-3 s each, depending on how busy the shared
machine is). Ratios hold where the seconds drift:

    evaluator child     started, the ex3 stub's function loaded, then killed as the graders
                        kill it (unsandboxed: the sandbox's own cost aside)
    check ex3           `python -m graders check ex3 --impl <solution>`: the grading process
                        alone (its evaluator child is sandboxed and not counted here)

Goals: the child costs no more than the bare import (it pauses the collector while it
imports, see graders/evaluator/child.py), and a whole `check` no more than twice it.

Not a test: `python -m bench --only startup` or `python -m bench.startup [--repeats N]`.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
from collections.abc import Callable

from bench import ROOT, row

GOALS = {"evaluator child": 1.0, "check ex3": 2.0}


def _cpu_of(action: Callable[[], object]) -> float:
    """CPU seconds of the child processes `action` starts and reaps."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    action()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def _bare_import() -> None:
    # os._exit: the import alone, without the interpreter's teardown after it
    subprocess.run([sys.executable, "-I", "-c", "import torch, os; os._exit(0)"], check=True)


def _evaluator_child() -> None:
    from graders.evaluator.process import Evaluator
    from graders.properties.forward_noise import SUITE
    stub = next((ROOT / "exercises").glob("*/ex3_*.py"))
    with Evaluator({"ex3.py": stub}, sandbox=False) as child:
        child.load("ex3.py", SUITE.function, SUITE.params, display="ex3.py")


def _check() -> None:
    solution = ROOT / "exercises" / "solutions" / "ex3" / "solution.py"
    subprocess.run([sys.executable, "-m", "graders", "check", "ex3", "--impl", str(solution)],
                   cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def bench(repeats: int = 7) -> dict[str, float]:
    """Print one row per process; return {name: median CPU seconds}."""
    repeats = max(repeats, 7)
    cases = {"import torch": _bare_import, "evaluator child": _evaluator_child,
             "check ex3": _check}
    samples: dict[str, list[float]] = {name: [] for name in cases}
    _bare_import()  # warm the page cache once, unmeasured
    for _ in range(repeats):  # interleaved, so a change in the machine's speed hits all alike
        for name, action in cases.items():
            samples[name].append(_cpu_of(action))
    medians = {name: statistics.median(xs) for name, xs in samples.items()}
    base = medians["import torch"]
    for name, xs in samples.items():  # each goal is a ratio, in seconds of this run's import
        goal = GOALS.get(name)
        row(f"{name} (CPU)", xs, None if goal is None else round(goal * base, 2),
            f"{medians[name] / base:.2f}x import torch"
            + ("" if goal is None else f" (goal <= {goal:g}x)"))
    return medians


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    bench(parser.parse_args().repeats)
