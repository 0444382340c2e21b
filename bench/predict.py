"""`make bench` part: predict-then-run exercises end to end (predict, then a check that runs the
experiment), each repeat in fresh state and output folders. Goals: ex1 <= 20 s, ex2 <= 40 s
(the published version re-ran the whole PushT training, about 60 s per run on this machine).

Not collected by pytest. Run alone: python -m bench --only predict [--repeats N]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from bench import ROOT, row

GOALS = {"ex1": 20.0, "ex2": 40.0}
# Through the real CLI once it exists; before that, the same two calls from a fresh interpreter.
DRIVER = ("import sys; from graders.predict import predict, grade_predict; "
          "sys.exit(predict(sys.argv[1], 'A') or grade_predict(sys.argv[1]).exit_code)")


def end_to_end(exercise: str, repeats: int) -> list[float]:
    use_cli = (ROOT / "graders" / "__main__.py").exists()
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, Z2R_STATE_DIR=f"{tmp}/z2r", Z2R_EXERCISE_OUTPUTS=f"{tmp}/out",
                       PYTHONPATH=str(ROOT))
            steps = ([[sys.executable, "-m", "graders", "predict", exercise, "A"],
                      [sys.executable, "-m", "graders", "check", exercise]] if use_cli
                     else [[sys.executable, "-c", DRIVER, exercise]])
            t0 = time.perf_counter()
            for cmd in steps:
                subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times


def bench(repeats: int) -> None:
    how = "CLI" if (ROOT / "graders" / "__main__.py").exists() else "functions"
    for exercise, goal in GOALS.items():
        row(f"{exercise} predict + check ({how})", end_to_end(exercise, repeats), goal,
            "runs: 1" if exercise == "ex1" else "runs: 2, concurrently")


if __name__ == "__main__":
    bench(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
