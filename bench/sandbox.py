"""Benchmark of one sandboxed grading's fixed cost: an evaluator child started (bubblewrap,
the init, setpriv, the interpreter importing torch), a learner file loaded, one call, and the
child closed and reaped. Medians over fresh children, beside the same without the sandbox, so
the sandbox's own share is the difference.

Not a test: `python -m bench --only sandbox` or `python -m bench.sandbox [--repeats N]`.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

LEARNER = ("def forward_noise(x0, noise, acp):\n"
           "    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise\n")


def one_grading(path: Path, sandbox: bool) -> float:
    import torch

    from graders.evaluator.process import Evaluator
    start = time.perf_counter()
    with Evaluator({"learner.py": path}, sandbox=sandbox) as ev:
        fn = ev.load("learner.py", "forward_noise", ("x0", "noise", "acp"), display="learner.py",
                     call_limit=60.0)
        fn(torch.ones(4), torch.zeros(4), 0.5)
    return time.perf_counter() - start


def bench(repeats: int) -> None:
    from graders.evaluator.sandbox import unavailable
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "learner.py"
        path.write_text(LEARNER)
        one_grading(path, False)  # warm the file caches once, unmeasured
        kinds = [("no sandbox", False)] + ([("sandboxed", True)] if not unavailable() else [])
        medians = {}
        for name, sandbox in kinds:
            times = [one_grading(path, sandbox) for _ in range(max(repeats, 5))]
            medians[name] = statistics.median(times)
            print(f"{'evaluator start+load+call, ' + name:<44} median {medians[name]:6.2f} s "
                  f"(n={len(times)}, min {min(times):.2f})", flush=True)
        if len(medians) == 2:
            ratio = medians["sandboxed"] / medians["no sandbox"]
            extra = medians["sandboxed"] - medians["no sandbox"]
            print(f"{'the sandbox costs':<44} {extra:+.2f} s a grading ({ratio:.2f}x)",
                  flush=True)
        if unavailable():
            print(f"no sandbox here: {unavailable()}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    bench(parser.parse_args().repeats)
