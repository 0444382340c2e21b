"""Property-based grading: run a suite of behavioural properties against a learner function.

A suite (one per graded function, see `graders.check_forward_noise`) lists `Property`
objects. A property draws one case from a Hypothesis strategy and raises `PropertyFailure`
with a message in the learner's terms (acp, the coefficient observed, the value expected) when
the learner's function misbehaves on it; Hypothesis shrinks the case, so the message the
learner reads is about the smallest counterexample found. After the properties, the suite's
`diagnose` looks at the failure pattern and names a likely misconception when it recognises
one.

Outcomes are kept apart: a function that raises NotImplementedError on its first call (or a
bug hunt whose function still behaves exactly like the shipped stub) is *not attempted* and
earns nothing; a failing check is a failure; a grader that breaks is an *error*, never a pass.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.errors import Flaky, HypothesisException

from graders.learner import (
    BoundedText,
    LearnerFunction,
    LearnerProblem,
    LearnerTimeout,
    NotAttempted,
    load_function,
)
from graders.metadata import Exercise, read_literal
from graders.profiles import grading_settings, profile_name
from graders.results import ExerciseResult, TestResult

CALL_LIMIT_S = 2.0        # one call of a learner function (a correct one takes microseconds)
BUDGET_S = 10.0           # all calls of one exercise together


class PropertyFailure(Exception):
    """The learner's function violates a property; `str()` is the learner-facing message."""


class GraderBug(Exception):
    """The grader itself failed: reported as state "error", never as a learner failure."""


@dataclasses.dataclass
class Property:
    key: str                           # stable id, e.g. "agrees_with_reference"
    title: str                         # what the learner reads, e.g. "agrees with the reference"
    check: Callable[..., None]         # check(learner, case) raises PropertyFailure
    cases: st.SearchStrategy | None    # None: check(learner) runs once, no generated case
    examples: Callable[[], list] | None = None   # explicit cases tried before generated ones
    share: float = 1.0                 # of the profile's examples: structural checks need fewer


@dataclasses.dataclass
class Suite:
    function: str
    params: tuple[str, ...]
    properties: list[Property]
    probe: Callable[[LearnerFunction], Any]                        # one plain call
    diagnose: Callable[[LearnerFunction, set[str]], list[str]]     # misconceptions
    untouched: Callable[[LearnerFunction], bool] | None = None     # still the shipped bug
    not_attempted_text: str = ""


# ---- formatting helpers shared by the suites ------------------------------------------------
def num(x: float) -> str:
    """A number as a learner reads it: 6 significant digits."""
    x = float(x)
    if math.isnan(x) or math.isinf(x):
        return str(x)
    return f"{x:.6g}"


def values(t: Any, limit: int = 6) -> str:
    """A tensor's values, at most `limit` of them, as a flat list."""
    flat = t.detach().reshape(-1).tolist()
    shown = ", ".join(num(v) for v in flat[:limit])
    return f"[{shown}{', …' if len(flat) > limit else ''}]"


def tensor_text(t: Any) -> str:
    return f"{str(t.dtype).replace('torch.', '')} tensor of shape {tuple(t.shape)}"


def check_output(out: Any, shape: Sequence[int], dtype: Any, name: str, inputs: str) -> None:
    """The contract every graded function shares: a tensor of the expected shape and dtype,
    finite when its inputs are."""
    import torch
    if not isinstance(out, torch.Tensor):
        raise PropertyFailure(f"{name} returned {type(out).__name__} ({_short(out)}) for "
                              f"{inputs}; it must return a torch tensor")
    if out.layout != torch.strided or out.device.type != "cpu":
        raise PropertyFailure(f"{name} returned a {out.layout} tensor on {out.device} for "
                              f"{inputs}; return an ordinary (dense) CPU tensor like its inputs")
    if tuple(out.shape) != tuple(shape):
        raise PropertyFailure(f"{name} returned shape {tuple(out.shape)} for {inputs}; "
                              f"expected shape {tuple(shape)}")
    if out.dtype != dtype:
        raise PropertyFailure(f"{name} returned {str(out.dtype).replace('torch.', '')} for "
                              f"{inputs}; expected {str(dtype).replace('torch.', '')} (keep "
                              "the inputs' dtype)")
    if out.is_complex() or not bool(torch.isfinite(out).all()):
        bad = int((~torch.isfinite(out)).sum()) if not out.is_complex() else out.numel()
        raise PropertyFailure(f"{name} returned {bad} non-finite value(s) (NaN or inf) for "
                              f"finite {inputs}: {values(out)}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ---- running a suite ------------------------------------------------------------------------
def _run_property(prop: Property, learner: LearnerFunction) -> None:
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
    test()


def _flaky_message(err: BaseException, name: str) -> str:
    inner = [e for e in getattr(err, "exceptions", ()) if isinstance(e, (PropertyFailure,
                                                                          LearnerProblem))]
    detail = f"\n{inner[0]}" if inner else ""
    return (f"{name} gave a different outcome when the same case was tried again: does it draw "
            f"random numbers or keep state between calls? It must depend on its inputs only."
            f"{detail}")


def run_suite(suite: Suite, exercise: Exercise, impl_path: Path | None = None, *,
              call_limit: float | None = None, budget: float | None = None) -> ExerciseResult:
    """Grade `impl_path` (default: the exercise's own file) with `suite`."""
    path = Path(impl_path) if impl_path is not None else exercise.path
    shown = exercise.relpath() if impl_path is None else str(path)
    call_limit = call_limit if call_limit is not None else float(
        exercise.meta.get("time_limit_s", CALL_LIMIT_S))
    budget = budget if budget is not None else BUDGET_S
    share = exercise.points / len(suite.properties)
    output = BoundedText()
    extra: dict[str, Any] = {"kind": exercise.kind, "file": shown, "profile": profile_name()}
    reflection_text = _reflection(exercise, path, extra)
    next_step = f"edit {shown}, then run:  pytest -k {exercise.id}" if impl_path is None \
        else f"edit {shown}, then run:  python -m graders check {exercise.id} --impl {shown}"

    def result(state: str, tests: list[TestResult], message: str) -> ExerciseResult:
        notes = [message] + ([reflection_text] if reflection_text else [])
        printed = output.summary(f"Your code ({shown})")
        if printed:
            notes.append(printed)
            extra["printed_characters"] = output.total
        done = state == "passing"
        return ExerciseResult(exercise.id, state, tests, extra, "\n\n".join(notes),
                              exercise.title, exercise.kind, exercise.points,
                              "" if done else next_step)

    started = time.perf_counter()
    try:
        learner = load_function(path, suite.function, suite.params, call_limit=call_limit,
                                budget=budget, output=output)
    except (LearnerProblem, LearnerTimeout) as err:
        text = getattr(err, "message", None) or str(err)
        tests = [TestResult(p.title, 0.0, share, "failed", f"not run: {text}")
                 for p in suite.properties]
        extra["failed_checks"] = [p.key for p in suite.properties]
        return result("failing", tests, f"Your file cannot be graded yet: {text}")

    try:
        suite.probe(learner)
    except NotAttempted as err:
        tests = [TestResult(p.title, 0.0, share, "failed", f"not attempted: {err}")
                 for p in suite.properties]
        extra["failed_checks"] = [p.key for p in suite.properties]
        return result("not_attempted", tests, suite.not_attempted_text or
                      f"Not attempted: {err}.")
    except (LearnerProblem, LearnerTimeout, PropertyFailure, Exception):
        pass  # the properties below report it, each in its own terms

    tests: list[TestResult] = []
    failed: list[str] = []
    stop: str | None = None
    for prop in suite.properties:
        if stop:
            tests.append(TestResult(prop.title, 0.0, share, "failed", f"not run: {stop}"))
            failed.append(prop.key)
            continue
        try:
            _run_property(prop, learner)
        except LearnerTimeout as err:
            stop = f"an earlier call did not return in time ({err.message})"
            tests.append(TestResult(prop.title, 0.0, share, "failed", err.message))
            failed.append(prop.key)
        except (PropertyFailure, LearnerProblem) as err:
            tests.append(TestResult(prop.title, 0.0, share, "failed", str(err)))
            failed.append(prop.key)
        except Flaky as err:  # FlakyFailure too: the same case passed once and failed once
            tests.append(TestResult(prop.title, 0.0, share, "failed",
                                    _flaky_message(err, suite.function)))
            failed.append(prop.key)
        except (HypothesisException, Exception) as err:
            raise GraderBug(f"the {prop.key} check of {exercise.id} broke: "
                            f"{type(err).__name__}: {err}") from err
        else:
            tests.append(TestResult(prop.title, share, share, "passed", ""))
    extra["failed_checks"] = failed
    extra["calls"] = learner.calls
    extra["grading_seconds"] = round(time.perf_counter() - started, 3)

    if not failed:
        return result("passing", tests, f"All {len(tests)} checks pass.")
    misconceptions: list[str] = []
    if not stop:
        try:
            misconceptions = suite.diagnose(learner, set(failed))
        except (LearnerProblem, LearnerTimeout, PropertyFailure, ArithmeticError,
                ValueError, TypeError, RuntimeError):
            misconceptions = []  # a diagnosis is a bonus; its own trouble is not reported
    extra["misconceptions"] = misconceptions
    lines = [f"{len(failed)} of {len(tests)} checks fail."]
    lines += [f"Likely misconception: {m}" for m in misconceptions]
    message = "\n".join(lines)
    if suite.untouched is not None and not stop:
        try:
            untouched = suite.untouched(learner)
        except (LearnerProblem, LearnerTimeout, Exception):
            untouched = False
        if untouched:
            for test in tests:
                test.score = 0.0
            extra["untouched"] = True
            return result("not_attempted", tests, f"{suite.not_attempted_text}\n\n{message}")
    first = next((t for t in tests if not t.passed), None)
    if first is not None and misconceptions:  # once, on the first failure the learner reads
        first.output = f"{first.output}\nLikely misconception: {misconceptions[0]}"
    return result("failing", tests, message)


def _reflection(exercise: Exercise, path: Path, extra: dict) -> str:
    """The exercise's written answer (ungraded): into extra_data; a reminder while empty."""
    spec = exercise.reflection
    if not spec:
        return ""
    try:
        answer = read_literal(path, spec["variable"], "")
    except Exception:  # an unreadable answer is reported as empty, never as a crash
        answer = ""
    answer = answer.strip() if isinstance(answer, str) else ""
    extra["reflection"] = {"variable": spec["variable"], "question": spec["question"],
                           "answer": answer}
    if answer:
        return f"Your answer to \"{spec['question']}\" is recorded for your instructor " \
               "(not graded)."
    return (f"Reminder: {spec['question']} Write one sentence in {spec['variable']} at the "
            "top of your file, ideally before you fix anything. It is not graded; your "
            "instructor reads it.")
