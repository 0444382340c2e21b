"""Grading a submission in its own process, with a wall-clock limit (batch grading).

A learner's own run stays in one process (`pytest -k ex3`, `python -m graders check`): torch
costs ~2 s to import, and the in-process time limit interrupts pure-Python loops. A class's
submissions are different: one of them may call os._exit, crash the interpreter, or hang in
native code. `grade_in_subprocess` runs

    python -m graders.isolation EX IMPL OUT.json

in a fresh process group, kills the group at the limit, and turns every way the child can end
into an ExerciseResult: its own JSON when it wrote one, a failing result naming the timeout
or the abrupt exit otherwise.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from graders.metadata import ROOT, get_exercise
from graders.results import ExerciseResult, TestResult, write_json_atomic

DEFAULT_TIMEOUT_S = 60.0
STDERR_TAIL = 1500


def _failing(exercise_id: str, root: Path, message: str, state: str = "failing") -> ExerciseResult:
    try:
        exercise = get_exercise(exercise_id, root)
        title, kind, points = exercise.title, exercise.kind, exercise.points
    except Exception:  # the message matters more than the metadata here
        title, kind, points = "", "", 1.0
    test = TestResult(f"{exercise_id}: {title or 'grading'}", 0.0, points, "failed", message)
    return ExerciseResult(exercise_id, state, [test], {"isolated": True}, message, title, kind,
                          points)


def grade_in_subprocess(exercise_id: str, impl_path: str | Path, *,
                        timeout: float = DEFAULT_TIMEOUT_S, root: Path | None = None,
                        env: dict | None = None, time_limit: float | None = None
                        ) -> ExerciseResult:
    """Grade `impl_path` as exercise `exercise_id` in a child process; never raises for
    anything the submission does."""
    root = Path(root) if root is not None else ROOT
    with tempfile.TemporaryDirectory(prefix="z2r-grade-") as tmp:
        out = Path(tmp) / "result.json"
        cmd = [sys.executable, "-m", "graders.isolation", exercise_id, str(impl_path), str(out),
               "--root", str(root)] + ([] if time_limit is None else
                                       ["--time-limit", str(time_limit)])
        child_env = dict(os.environ if env is None else env)
        child_env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT)] + ([child_env["PYTHONPATH"]] if child_env.get("PYTHONPATH") else []))
        proc = subprocess.Popen(cmd, cwd=root, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, env=child_env, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            return _failing(exercise_id, root, f"grading did not finish within {timeout:g} s "
                            "(the submission hangs, perhaps in native code); it was stopped")
        stderr = err.decode("utf-8", "replace")[-STDERR_TAIL:].strip()
        if out.is_file():
            try:
                return ExerciseResult.from_dict(json.loads(out.read_text(encoding="utf-8")))
            except (ValueError, TypeError, KeyError) as bad:
                return _failing(exercise_id, root, f"the grading process wrote an unreadable "
                                f"result ({bad})", state="error")
        how = f"was killed by signal {-proc.returncode}" if proc.returncode < 0 else \
            f"ended with exit code {proc.returncode}"
        return _failing(exercise_id, root,
                        f"the grading process {how} before writing a result: the submission "
                        "may call os._exit or crash the interpreter."
                        + (f"\nLast output:\n{stderr}" if stderr else ""))


def main(argv: list[str] | None = None) -> int:
    """Child side: grade, write the result as JSON (exit 0 whatever the grade)."""
    import argparse
    parser = argparse.ArgumentParser(prog="python -m graders.isolation")
    parser.add_argument("exercise")
    parser.add_argument("impl")
    parser.add_argument("out")
    parser.add_argument("--root", type=Path, default=ROOT)
    parser.add_argument("--time-limit", type=float, default=None)
    args = parser.parse_args(argv)
    from graders.grading import grade
    try:
        result = grade(args.exercise, args.impl, root=args.root, time_limit=args.time_limit)
    except Exception as err:  # usage or environment: recorded as an error result
        result = _failing(args.exercise, args.root, f"could not be graded: "
                          f"{type(err).__name__}: {err}", state="error")
    write_json_atomic(Path(args.out), result.to_dict())
    return 0


if __name__ == "__main__":
    sys.exit(main())
