"""The single grading entry point: `grade(exercise, impl_path=None) -> ExerciseResult`.

Dispatch by kind: bughunt and completion exercises go to the property suite registered for
their function; predict exercises go to `graders.predict` (written separately, imported
lazily: until it exists, those paths fail with a clear "not available yet").
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from graders.metadata import ROOT, Exercise, get_exercise
from graders.results import ExerciseResult, TestResult

# function name -> module holding its SUITE
SUITES = {
    "forward_noise": "graders.check_forward_noise",
    "reverse_posterior_mean": "graders.check_reverse_step",
}


class UsageError(Exception):
    """Bad usage (exit 2): an option that does not apply, a file that does not exist."""


class GraderUnavailable(Exception):
    """A part of the harness that is not there or does not import (exit 2)."""


def load_predict() -> Any:
    """graders.predict, or GraderUnavailable with a message saying why not."""
    try:
        return importlib.import_module("graders.predict")
    except ModuleNotFoundError as err:
        if err.name == "graders.predict":
            raise GraderUnavailable("predict-then-run grading is not available yet "
                                    "(graders/predict.py is missing)") from err
        raise GraderUnavailable(f"graders.predict cannot be imported: {err}") from err
    except Exception as err:  # a broken module is an environment problem, not a learner's
        raise GraderUnavailable(f"graders.predict cannot be imported: "
                                f"{type(err).__name__}: {err}") from err


def suite_for(exercise: Exercise) -> Any:
    module_name = SUITES.get(exercise.function or "")
    if module_name is None:
        raise GraderUnavailable(f"{exercise.id}: no property grader for function "
                                f"{exercise.function!r} (known: {', '.join(SUITES)})")
    return importlib.import_module(module_name).SUITE


def _from_predict(exercise: Exercise, result: Any) -> ExerciseResult:
    """Adapt graders.predict's result (its own dataclass, or an ExerciseResult)."""
    if isinstance(result, ExerciseResult):
        return result
    state = getattr(result, "state", "error")
    state = state if state in ("not_attempted", "predicted", "checked", "error") else "error"
    output = str(getattr(result, "output", "")).rstrip()
    max_score = float(getattr(result, "max_score", exercise.points))
    score = float(getattr(result, "score", 0.0))
    passed = getattr(result, "exit_code", 1) == 0
    test = TestResult(f"{exercise.id}: {exercise.title}", score, max_score,
                      "passed" if passed else "failed", output)
    next_step = ""
    if not passed:
        try:
            next_step = load_predict().predict_status(exercise)[1]
        except Exception:
            next_step = f"python -m graders check {exercise.id}"
    return ExerciseResult(exercise.id, state, [test], dict(getattr(result, "extra_data", {})),
                          output, exercise.title, exercise.kind, max_score, next_step)


def grade(exercise: Exercise | str, impl_path: str | Path | None = None, *,
          root: str | Path | None = None, time_limit: float | None = None) -> ExerciseResult:
    """Grade one exercise: the learner's file, or `impl_path` in its place.

    Raises ExerciseNotFound / MetadataError (unknown id, broken metadata), UsageError and
    GraderUnavailable; everything the learner's code does wrong is a result, not an
    exception. A grader that breaks returns state "error"."""
    if not isinstance(exercise, Exercise):
        exercise = get_exercise(exercise, Path(root) if root else ROOT)
    if exercise.kind == "predict":
        if impl_path is not None:
            raise UsageError(f"--impl applies to bughunt and completion exercises; "
                             f"{exercise.id} is predict-then-run")
        predict = load_predict()
        return _from_predict(exercise, predict.grade_predict(exercise))
    if impl_path is not None and not Path(impl_path).is_file():
        raise UsageError(f"--impl {impl_path}: no such file")
    suite = suite_for(exercise)
    from graders.suite import GraderBug, run_suite
    try:
        return run_suite(suite, exercise, Path(impl_path) if impl_path else None,
                         call_limit=time_limit)
    except GraderBug as err:
        return ExerciseResult(
            exercise.id, "error",
            [TestResult(f"{exercise.id}: {exercise.title}", 0.0, exercise.points, "failed",
                        str(err))],
            {"kind": exercise.kind, "error": str(err)},
            f"{err}\nThis is a problem of the grader, not of your code: tell your instructor.",
            exercise.title, exercise.kind, exercise.points)
