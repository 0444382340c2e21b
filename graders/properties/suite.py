"""Property-based grading: run a suite of behavioural properties against a learner function.

A suite (one per graded function, see `graders.properties.forward_noise`; what it is made of,
`graders.properties.checks`) lists `Property` objects. A property draws one case from a
Hypothesis strategy and raises `PropertyFailure` with a message in the learner's terms (acp,
the coefficient observed, the value expected) when the learner's function misbehaves on it;
Hypothesis shrinks the case, so the message the learner reads is about the smallest
counterexample found. After the properties, the suite's `diagnose` probes the function further
and names a likely misconception when it sees one (graders/properties/common.py: the table
both graders share). This module runs the checks and asks the function its first calls
again; `graders.properties.report` turns their outcome into the result the learner reads.

Outcomes are kept apart: a function that raises NotImplementedError on its first call (or a
bug hunt whose function still behaves exactly like the shipped stub) is *not attempted* and
earns nothing, and so does a bug hunt whose file's code is still the shipped one
(EXERCISE["stub"], compared without running it); a failing check is a failure; a grader that
breaks is an *error*, never a pass.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from pathlib import Path
from typing import Any

from hypothesis import example, given, seed
from hypothesis.errors import Flaky, HypothesisException

from graders.evaluator.errors import LearnerProblem, LearnerStopped, NotAttempted
from graders.evaluator.process import FILE_LIMIT, Evaluator
from graders.evaluator.remote import RemoteFunction
from graders.metadata import Exercise
from graders.profiles import grading_key, grading_settings, profile_name, stable_seed
from graders.properties.checks import GraderBug, Property, PropertyFailure, Suite
from graders.properties.report import (
    STOP_FLAGS,
    Checked,
    Report,
    code_is_shipped,
    failing_result,
    read_reflection,
    still_shipped,
)
from graders.results import ExerciseResult

BUDGET_S = 10.0           # all calls of one exercise together
REPLAYED = 48             # first calls kept and asked again (graders: _replay)
REPLAY_TOTAL = 1200       # at least this many calls in all before a verdict (the toy's
                          # training makes 2,000: a function right for its first thousand
                          # calls only is caught)


# ---- running a suite ------------------------------------------------------------------------
def _run_property(prop: Property, learner: RemoteFunction, seed_key: str) -> None:
    if prop.cases is None:
        prop.check(learner)
        return

    def body(case: Any) -> None:
        prop.check(learner, case)

    # Explicit cases first: the simplest inputs on which a typical mistake shows, so most
    # wrong answers fail at once on a tiny case instead of after a search and a shrink.
    for case in reversed(prop.examples() if prop.examples else []):  # run in listed order
        body = example(case=case)(body)
    test = grading_settings(prop.share)(given(case=prop.cases)(body))
    chosen = stable_seed(f"{seed_key}:{prop.key}")
    if chosen is not None:  # the same examples for the same exercise version, every run
        test = seed(chosen)(test)
    test()


def _flaky_message(err: BaseException, name: str) -> str:
    inner = [e for e in getattr(err, "exceptions", ()) if isinstance(e, (PropertyFailure,
                                                                          LearnerProblem))]
    detail = f"\n{inner[0]}" if inner else ""
    return (f"{name} gave a different outcome when the same case was tried again: does it draw "
            f"random numbers or keep state between calls? It must depend on its inputs only."
            f"{detail}")

def run_suite(suite: Suite, exercise: Exercise, path: Path, evaluator: Evaluator, *,
              name: str, shown: str, next_step: str, call_limit: float | None = None,
              budget: float | None = None, hint_step: int = 0) -> ExerciseResult:
    """Grade the file `path`, given to `evaluator` as `name`, with `suite`. The learner's
    code runs only in the evaluator's child; every verdict is decided here."""
    # one call's limit: the caller's (grade-dir --time-limit), else the exercise's, else the
    # evaluator's own (evaluator.process.Limits.call_s, its one definition)
    if call_limit is None and exercise.meta.get("time_limit_s") is not None:
        call_limit = float(exercise.meta["time_limit_s"])
    extra: dict[str, Any] = {"kind": exercise.kind, "file": shown, "profile": profile_name(),
                             "sandbox": "bubblewrap" if evaluator.sandboxed else "none",
                             "isolation": evaluator.isolation,
                             "hint_level": hint_step}
    report = Report(suite, exercise, evaluator, shown, next_step, hint_step, extra)
    report.reflection = read_reflection(exercise, path, extra)
    report.shipped = code_is_shipped(exercise, path)
    started = time.perf_counter()
    try:
        report.learner = evaluator.load(name, suite.function, suite.params, display=shown,
                                        call_limit=call_limit,
                                        budget=budget if budget is not None else BUDGET_S)
    except LearnerStopped as err:
        return report.stopped(err, "Your file cannot be graded")
    except LearnerProblem as err:
        return report.all_failed("failing", f"not run: {err}",
                                 f"Your file cannot be graded yet: {err}")
    report.learner.log, report.learner.log_limit = [], REPLAYED   # the probe's call included
    try:
        suite.probe(report.learner)
    except NotAttempted as err:
        return report.all_failed("not_attempted", f"not attempted: {err}",
                                 suite.not_attempted_text or f"Not attempted: {err}.")
    except LearnerStopped as err:
        return report.stopped(err, "Grading stopped")
    except (LearnerProblem, PropertyFailure, Exception):
        pass  # the properties below report it, each in its own terms

    seed_key = _seed_key(exercise, evaluator, name)
    checked = _run_properties(report, seed_key)
    # the shipped bug (it always fails a check) earns nothing whatever its answers later:
    # asking it again proves nothing
    report.untouched = still_shipped(report) \
        if checked.stopped is None and checked.failed else ""
    if checked.stopped is None and not report.untouched:
        _replay(report, checked, seed_key)
    extra["failed_checks"] = checked.failed
    extra["calls"] = report.learner.calls
    extra["grading_seconds"] = round(time.perf_counter() - started, 3)
    if not checked.failed:
        return report.result("passing", report.scored(checked.outputs),
                             f"All {len(checked.outputs)} checks pass.")
    return failing_result(report, checked)


def _seed_key(exercise: Exercise, evaluator: Evaluator, name: str) -> str:
    """What every property's examples are drawn from: the exercise's version, the grading key
    (graders/profiles.py) and the graded file's bytes, as the child was given them."""
    digest = hashlib.sha256()
    with contextlib.suppress(OSError):
        with open(evaluator.scratch / name, "rb") as copy:   # the trusted side's own copy
            digest.update(copy.read(FILE_LIMIT + 1))
    key = hashlib.sha256(grading_key().encode("utf-8")).hexdigest()[:16]
    return f"{exercise.id}:v{exercise.meta.get('version', 1)}:{key}:{digest.hexdigest()[:16]}"


def _replay(report: Report, checked: Checked, seed_key: str) -> None:
    """Ask the first REPLAYED calls again, last first, then round and round in a drawn order,
    until the function has been called REPLAY_TOTAL times or more (a drawn number): a graded
    function's answers depend on its inputs only, so a file that answers differently by call
    count or call order (right while it is being graded, wrong once training has called it a
    thousand times) has none of its answers count."""
    import random

    import torch
    learner = report.learner
    log, learner.log = list(learner.log or []), None
    if not log:
        return
    draw = random.Random(seed_key)
    total = REPLAY_TOTAL + draw.randrange(REPLAY_TOTAL // 4)
    order = list(reversed(range(len(log))))
    while learner.calls + len(order) < total:
        order += draw.sample(range(len(log)), len(log))
    for index in order[:max(len(log), total - learner.calls)]:
        args, first = log[index]
        try:
            again = learner(*(a.clone() if isinstance(a, torch.Tensor) else a for a in args))
        except LearnerStopped as err:
            checked.stopped = err
            report.extra[STOP_FLAGS[err.kind]] = True
            message = err.message
        except LearnerProblem as err:
            message = f"{report.suite.function} raised when asked again: {err}"
        else:
            same = (isinstance(first, torch.Tensor) and isinstance(again, torch.Tensor)
                    and first.dtype == again.dtype and first.shape == again.shape
                    and bool(((first == again) | (first.isnan() & again.isnan())).all())) \
                or (not isinstance(first, torch.Tensor) and not isinstance(again, torch.Tensor))
            if same:
                continue
            message = (f"{report.suite.function} gave another answer to inputs it had answered "
                       f"before (call {index + 1}), when asked them again as call "
                       f"{learner.calls}: a graded function must depend on its inputs only, "
                       "not on how often or in what order it is called")
        report.extra["replay_differs"] = True
        for key in checked.outputs:
            checked.outputs[key] = f"not counted: {message}"
        checked.failed = list(checked.outputs)
        return


def _run_properties(report: Report, seed_key: str) -> Checked:
    """Each property in turn; after a stop the rest are reported as not run, not waited for."""
    checked = Checked()
    function = report.suite.function
    for prop in report.suite.properties:
        if checked.stopped is not None:
            checked.outputs[prop.key] = (f"not run: an earlier call stopped grading "
                                         f"({checked.stopped.message})")
            checked.failed.append(prop.key)
            continue
        try:
            _run_property(prop, report.learner, seed_key)
        except LearnerStopped as err:
            checked.stopped = err
            report.extra[STOP_FLAGS[err.kind]] = True
            output = err.message
        except (PropertyFailure, LearnerProblem) as err:
            output = str(err)
        except Flaky as err:  # FlakyFailure too: the same case passed once and failed once
            output = _flaky_message(err, function)
        except (HypothesisException, Exception) as err:
            raise GraderBug(f"the {prop.key} check of {report.exercise.id} broke: "
                            f"{type(err).__name__}: {err}") from err
        else:
            checked.outputs[prop.key] = None
            continue
        checked.outputs[prop.key] = output
        checked.failed.append(prop.key)
    return checked
