"""The single grading entry point: `grade(exercise, impl_path=None) -> ExerciseResult`.

Dispatch by kind: bughunt and completion exercises go to the property suite their metadata
names (EXERCISE["grader"], a module with a SUITE), run against an evaluator child
(graders.evaluator); predict exercises go to `graders.predict`.
"""

from __future__ import annotations

import dataclasses
import gc
import importlib
import sys
from pathlib import Path
from typing import Any

from graders.evaluator.process import Evaluator, Limits
from graders.metadata import ROOT, Exercise, get_exercise
from graders.results import ExerciseResult, no_score

# The harness's own property graders: the only modules EXERCISE["grader"] may name. The name is
# imported here, in the trusted process, so any other module (an exercise file naming itself,
# a submission's module) would run as whoever grades; it is refused before any import. A new
# grader module is added here when it is added to graders/properties/.
GRADER_MODULES = ("graders.properties.forward_noise", "graders.properties.reverse_step")


class UsageError(Exception):
    """Bad usage (exit 2): an option that does not apply, a file that does not exist."""


class GraderUnavailable(Exception):
    """A part of the harness that is not there or does not import (exit 2)."""


def load_predict() -> Any:
    """graders.predict, or GraderUnavailable with a message saying why it does not import."""
    try:
        return importlib.import_module("graders.predict")
    except Exception as err:  # a broken module is an environment problem, not a learner's
        raise GraderUnavailable(f"graders.predict cannot be imported: "
                                f"{type(err).__name__}: {err}") from err


def suite_for(exercise: Exercise) -> Any:
    """The suite EXERCISE["grader"] names (GraderUnavailable when it cannot be had): a module
    with a SUITE, or {"kind": "agreement", "reference": NAME, "region": REGION} for a drafted
    exercise whose function has no property grader (agreement with the reference on the
    region's real inputs, graders/properties/agreement.py)."""
    grader = exercise.grader
    if isinstance(grader, dict):
        from graders.properties.agreement import NoRealInputs, agreement_suite
        try:
            return agreement_suite(str(grader.get("reference")), exercise.function,
                                   str(grader.get("region", "core")))
        except NoRealInputs as err:
            raise GraderUnavailable(f"{exercise.id}: no agreement grader: {err}") from err
    if grader and grader not in GRADER_MODULES:
        raise GraderUnavailable(f"{exercise.id}: EXERCISE['grader'] is {grader!r}, which is not "
                                f"one of the harness's graders ({', '.join(GRADER_MODULES)}, "
                                "or {'kind': 'agreement', ...}); it was not imported")
    first = grader not in sys.modules
    try:
        suite = getattr(importlib.import_module(grader), "SUITE", None) if grader else None
    except Exception as err:  # a broken grader module is the harness's problem
        raise GraderUnavailable(f"{exercise.id}: its grader {grader} does not import "
                                f"({type(err).__name__}: {err})") from err
    if first:
        # What the import made (torch's ~2 million objects) lives as long as the process: a
        # garbage collection no longer walks it. Hypothesis collects once on its first test
        # (entropy.register_random), 0.1 s with torch walked, a learner's every `pytest -k`.
        gc.freeze()
    if suite is None or getattr(suite, "function", None) != exercise.function:
        raise GraderUnavailable(f"{exercise.id}: {grader or 'no grader'} has no SUITE for "
                                f"{exercise.function!r} (EXERCISE['grader'] names the module)")
    return suite


def grade(exercise: Exercise | str, impl_path: str | Path | None = None, *,
          root: str | Path | None = None, time_limit: float | None = None,
          evaluator: Evaluator | None = None) -> ExerciseResult:
    """Grade one exercise: the learner's file, or `impl_path` in its place.

    A code exercise is graded through an evaluator child (graders.evaluator): the learner's
    file is imported there and nowhere else. `evaluator`: one already started for this file
    (`prepare_evaluator`), so that its torch import overlaps this process's work.

    Raises ExerciseNotFound / MetadataError (unknown id, broken metadata), UsageError and
    GraderUnavailable; everything the learner's code does wrong is a result, not an
    exception. A grader that breaks returns state "error"."""
    if not isinstance(exercise, Exercise):
        exercise = get_exercise(exercise, Path(root) if root else ROOT)
    if exercise.kind == "predict":
        if impl_path is not None:
            raise UsageError(f"--impl applies to bughunt and completion exercises; "
                             f"{exercise.id} is predict-then-run")
        return load_predict().grade_predict(exercise)
    if impl_path is not None and not Path(impl_path).is_file():
        raise UsageError(f"--impl {impl_path}: no such file")
    path = Path(impl_path) if impl_path is not None else exercise.path
    shown = exercise.relpath() if impl_path is None else str(path)
    next_step = f"edit {shown}, then run:  pytest -k {exercise.id}" if impl_path is None \
        else f"edit {shown}, then run:  python -m graders check {exercise.id} --impl {shown}"
    from graders.properties.ladder import step_reached
    return grade_files([Job(exercise, path, shown, next_step, step_reached(exercise.id))],
                       time_limit=time_limit, evaluator=evaluator)[0]


def prepare_evaluator(exercise: Exercise, evaluator: Evaluator | None = None) -> Evaluator:
    """An evaluator for grade(exercise, evaluator=...): `evaluator` (one started earlier, still
    empty) or a new one, holding the exercise's file under the name grade() will ask for."""
    evaluator = evaluator if evaluator is not None else Evaluator()
    evaluator.add(f"0-{exercise.path.name}", exercise.path)
    return evaluator


@dataclasses.dataclass
class Job:
    """One code file to grade as one exercise."""
    exercise: Exercise
    path: Path
    shown: str              # the file's name in messages
    next_step: str = ""
    hint_step: int = 0      # the feedback ladder's step reached (graders.properties.ladder)


def grade_files(jobs: list[Job], *, time_limit: float | None = None,
                sandbox: bool | None = None, limits: Limits | None = None,
                evaluator: Evaluator | None = None) -> list[ExerciseResult]:
    """Grade several files with one evaluator child, started before the suites are imported
    (it imports torch meanwhile), or with `evaluator` when it holds them all. A file that
    stops the child (a hang, a crash, a broken channel) gets its verdict, and the files
    after it get a fresh child. Files of exercises whose graded function is the answer (a
    property grader's) are graded in a child without the reference package; a drafted
    exercise's (the agreement grader's) in one with it, since its stub takes the reference
    module's constants (graders/evaluator/process.py, LIBRARY)."""
    results: dict[int, ExerciseResult] = {}
    for with_reference in (False, True):
        pending = [(i, job) for i, job in enumerate(jobs) if _needs_reference(job) is
                   with_reference]
        given = evaluator if not with_reference else None
        while pending:
            files = {f"{i}-{job.path.name}": job.path for i, job in pending}
            if given is not None and set(files) <= set(given.files):
                child, given = given, None
            else:
                child = Evaluator(files, sandbox=sandbox, limits=limits,
                                  reference=with_reference)
            with child:
                while pending and not child.dead:
                    i, job = pending.pop(0)
                    child.start_exercise()
                    results[i] = _grade_one(job, f"{i}-{job.path.name}", child, time_limit)
    return [results[i] for i in range(len(jobs))]


def _needs_reference(job: Job) -> bool:
    return isinstance(job.exercise.grader, dict)   # an agreement grader: a drafted exercise


def _grade_one(job: Job, name: str, evaluator: Evaluator,
               time_limit: float | None) -> ExerciseResult:
    suite = suite_for(job.exercise)
    from graders.properties.checks import GraderBug
    from graders.properties.suite import run_suite
    try:
        return run_suite(suite, job.exercise, job.path, evaluator, name=name, shown=job.shown,
                         next_step=job.next_step, call_limit=time_limit, hint_step=job.hint_step)
    except GraderBug as err:
        return no_score(job.exercise, f"{err}\nThis is a problem of the grader, not of "
                            "your code: tell your instructor.")


