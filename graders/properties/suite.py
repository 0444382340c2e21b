"""Property-based grading: run a suite of behavioural properties against a learner function.

A suite (one per graded function, see `graders.properties.forward_noise`) lists `Property`
objects. A property draws one case from a Hypothesis strategy and raises `PropertyFailure`
with a message in the learner's terms (acp, the coefficient observed, the value expected) when
the learner's function misbehaves on it; Hypothesis shrinks the case, so the message the
learner reads is about the smallest counterexample found. After the properties, the suite's
`diagnose` probes the function further and names a likely misconception when it sees one
(graders/properties/common.py: the table both graders share).

Outcomes are kept apart: a function that raises NotImplementedError on its first call (or a
bug hunt whose function still behaves exactly like the shipped stub) is *not attempted* and
earns nothing, and so does a bug hunt whose file's code is still the shipped one
(EXERCISE["stub"], compared without running it); a failing check is a failure; a grader that
breaks is an *error*, never a pass.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hypothesis import example, given, seed
from hypothesis import strategies as st
from hypothesis.errors import Flaky, HypothesisException

from graders.evaluator import (
    FILE_LIMIT,
    Evaluator,
    LearnerProblem,
    LearnerStopped,
    NotAttempted,
    RemoteFunction,
    Returned,
    escaped,
)
from graders.metadata import Exercise, read_literal
from graders.profiles import grading_key, grading_settings, profile_name, stable_seed
from graders.properties import rubric
from graders.properties.ladder import next_help
from graders.results import ExerciseResult, TestResult, bounded, quote_learner_output

_STOP_FLAGS = {"timeout": "timed_out", "crashed": "crashed", "protocol": "protocol_error"}
BUDGET_S = 10.0           # all calls of one exercise together
ANSWER_LIMIT = 2000       # characters of the written answer kept for the instructor
REPLAY_NOTE = ("its answers change with how often or in what order it is called: a graded "
               "function keeps no state between calls and depends on its inputs only.")
REPLAYED = 48             # first calls kept and asked again (graders: _replay)
REPLAY_TOTAL = 1200       # at least this many calls in all before a verdict (the toy's
                          # training makes 2,000: a function right for its first thousand
                          # calls only is caught)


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
    probe: Callable[[RemoteFunction], Any]                        # one plain call
    diagnose: Callable[[RemoteFunction, set[str]], list[str]]     # misconceptions
    untouched: Callable[[RemoteFunction], bool] | None = None     # still the shipped bug
    not_attempted_text: str = ""
    worked: Callable[[RemoteFunction], str] | None = None         # the ladder's last step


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


def check_output(out: Any, shape: Sequence[int], dtype: Any, name: str, inputs: str) -> None:
    """The contract every graded function shares: a tensor of the expected shape and dtype,
    finite when its inputs are."""
    import torch
    if isinstance(out, Returned) and out.is_tensor:  # not a dense real CPU tensor
        if tuple(out.shape) != tuple(shape):
            raise PropertyFailure(f"{name} returned shape {tuple(out.shape)} for {inputs}; "
                                  f"expected shape {tuple(shape)}")
        if (out.layout, out.device) != ("strided", "cpu"):
            raise PropertyFailure(f"{name} returned a {out.layout} tensor on {out.device} for "
                                  f"{inputs}; return an ordinary (dense) CPU tensor like its "
                                  "inputs")
        raise PropertyFailure(f"{name} returned a {out.dtype} tensor for {inputs}; expected "
                              f"{str(dtype).replace('torch.', '')} (keep the inputs' dtype)")
    if not isinstance(out, torch.Tensor):
        what = out.text if isinstance(out, Returned) else f"{type(out).__name__} ({_short(out)})"
        raise PropertyFailure(f"{name} returned {what} for {inputs}; it must return a torch "
                              "tensor")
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


def printed_summary(learner: RemoteFunction | None, label: str) -> str:
    """What the learner's code printed, bounded ("" when it printed nothing)."""
    if learner is None or not learner.printed_total:
        return ""
    shown = quote_learner_output(learner.printed.rstrip())   # set apart from the report's lines
    kept, total = len(learner.printed), learner.printed_total
    if total <= kept:
        return f"{label} printed:\n{shown}"
    return (f"{label} printed {total:,} characters; the first {kept:,}:\n{shown}"
            f"\n… [{total - kept:,} more characters not shown]")


@dataclasses.dataclass
class _Report:
    """What one grading knows beside its checks (the exercise, the learner's handle, the
    help ladder's step) and how it turns a state, the checks' results and a message into the
    ExerciseResult the learner reads."""
    suite: Suite
    exercise: Exercise
    evaluator: Evaluator
    shown: str
    next_step: str
    hint_step: int
    extra: dict[str, Any]
    reflection: str = ""
    learner: RemoteFunction | None = None
    shipped: bool = False          # the file's code is still the shipped stub's
    untouched: str = ""            # the not-attempted text when it is still the shipped bug

    def scored(self, outputs: dict[str, str | None]) -> list[TestResult]:
        """One test per rubric item (graders/properties/rubric.py), from each check's outcome
        (`outputs`: key -> None when it passed, else its failure text)."""
        titles = {p.key: p.title for p in self.suite.properties}
        try:
            items = rubric.items(self.exercise.meta, titles, float(self.exercise.points))
        except rubric.RubricError as err:
            raise GraderBug(f"{self.exercise.id}: {err}") from err
        shown = {k: None if v is None else f"{titles[k]}: {v}" for k, v in outputs.items()}
        graded = rubric.earned(items, shown)
        self.extra["checks"] = {k: v is None for k, v in outputs.items()}
        self.extra["rubric"] = {item.key: ok for item, ok, _ in graded}
        return [TestResult(item.title, item.points if ok else 0.0, item.points,
                           "passed" if ok else "failed", why)
                for item, ok, why in graded]

    def result(self, state: str, tests: list[TestResult], message: str) -> ExerciseResult:
        notes = [message] + ([self.reflection] if self.reflection else [])
        if state != "passing":
            notes += self._help()
        printed = printed_summary(self.learner, f"Your code ({self.shown})")
        if printed:
            notes.append(printed)
            self.extra["printed_characters"] = self.learner.printed_total
        done = state == "passing"
        exercise = self.exercise
        return ExerciseResult(exercise.id, state, tests, self.extra, "\n\n".join(notes),
                              exercise.title, exercise.kind, exercise.points,
                              "" if done else self.next_step)

    def _help(self) -> list[str]:
        """The ladder's help for a result that does not pass (graders.properties.ladder)."""
        notes = []
        if self.hint_step >= 1 and self.exercise.hint:
            notes.append(f"Hint: {self.exercise.hint}")
        if self.hint_step >= 3 and self.suite.worked is not None and self.learner is not None \
                and not self.evaluator.dead:
            try:
                notes.append(self.suite.worked(self.learner))
            except (LearnerProblem, LearnerStopped):
                pass
        more = next_help(self.exercise.id, self.hint_step)
        return notes + ([more] if more else [])

    def all_failed(self, state: str, note: str, message: str, **flags: Any) -> ExerciseResult:
        """Every check failed with the same note (nothing could be checked)."""
        tests = self.scored({p.key: note for p in self.suite.properties})
        self.extra["failed_checks"] = [p.key for p in self.suite.properties]
        self.extra.update(flags)
        return self.result(state, tests, message)

    def stopped(self, err: LearnerStopped, message: str) -> ExerciseResult:
        # A broken channel is the learner's process's doing (only it writes the frames), so
        # it fails like a hang or a crash; an error is for faults of the trusted side.
        return self.all_failed("failing", f"not run: {err.message}", f"{message}: {err.message}",
                               **{_STOP_FLAGS[err.kind]: True})


@dataclasses.dataclass
class _Checked:
    """The properties' outcome: each one's failure text (None: it passed), the keys that
    failed, and the stop that cut the run short (a hang, a crash, a broken channel), if any."""
    outputs: dict[str, str | None] = dataclasses.field(default_factory=dict)
    failed: list[str] = dataclasses.field(default_factory=list)
    stopped: LearnerStopped | None = None


def run_suite(suite: Suite, exercise: Exercise, path: Path, evaluator: Evaluator, *,
              name: str, shown: str, next_step: str, call_limit: float | None = None,
              budget: float | None = None, hint_step: int = 0) -> ExerciseResult:
    """Grade the file `path`, given to `evaluator` as `name`, with `suite`. The learner's
    code runs only in the evaluator's child; every verdict is decided here."""
    # one call's limit: the caller's (grade-dir --time-limit), else the exercise's, else the
    # evaluator's own (evaluator.Limits.call_s, its one definition)
    if call_limit is None and exercise.meta.get("time_limit_s") is not None:
        call_limit = float(exercise.meta["time_limit_s"])
    extra: dict[str, Any] = {"kind": exercise.kind, "file": shown, "profile": profile_name(),
                             "sandbox": "bubblewrap" if evaluator.sandboxed else "none",
                             "isolation": evaluator.isolation,
                             "hint_level": hint_step}
    report = _Report(suite, exercise, evaluator, shown, next_step, hint_step, extra)
    report.reflection = _reflection(exercise, path, extra)
    report.shipped = _code_is_shipped(exercise, path)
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
    report.untouched = _still_shipped(report) \
        if checked.stopped is None and checked.failed else ""
    if checked.stopped is None and not report.untouched:
        _replay(report, checked, seed_key)
    extra["failed_checks"] = checked.failed
    extra["calls"] = report.learner.calls
    extra["grading_seconds"] = round(time.perf_counter() - started, 3)
    if not checked.failed:
        return report.result("passing", report.scored(checked.outputs),
                             f"All {len(checked.outputs)} checks pass.")
    return _failing(report, checked)


def _seed_key(exercise: Exercise, evaluator: Evaluator, name: str) -> str:
    """What every property's examples are drawn from: the exercise's version, the grading key
    (graders/profiles.py) and the graded file's bytes, as the child was given them."""
    digest = hashlib.sha256()
    with contextlib.suppress(OSError):
        with open(evaluator.scratch / name, "rb") as copy:   # the trusted side's own copy
            digest.update(copy.read(FILE_LIMIT + 1))
    key = hashlib.sha256(grading_key().encode("utf-8")).hexdigest()[:16]
    return f"{exercise.id}:v{exercise.meta.get('version', 1)}:{key}:{digest.hexdigest()[:16]}"


def _replay(report: _Report, checked: _Checked, seed_key: str) -> None:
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
            report.extra[_STOP_FLAGS[err.kind]] = True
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


def _run_properties(report: _Report, seed_key: str) -> _Checked:
    """Each property in turn; after a stop the rest are reported as not run, not waited for."""
    checked = _Checked()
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
            report.extra[_STOP_FLAGS[err.kind]] = True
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


def _failing(report: _Report, checked: _Checked) -> ExerciseResult:
    """The result of a run with failed checks: the diagnosis (shown from the ladder's step 2),
    an error for a forged or broken channel, not attempted for the shipped bug untouched."""
    suite, learner, extra = report.suite, report.learner, report.extra
    misconceptions: list[str] = []
    if checked.stopped is None:
        try:
            misconceptions = suite.diagnose(learner, set(checked.failed))
        except (LearnerProblem, LearnerStopped, PropertyFailure, ArithmeticError,
                ValueError, TypeError, RuntimeError):
            misconceptions = []  # a diagnosis is a bonus; its own trouble is not reported
    if extra.get("replay_differs") and not any("same inputs" in m for m in misconceptions):
        # seen: the same inputs answered two ways. A grader's own diagnosis of that (random
        # draws) stays; any other is of what the function does now, not of why it changed
        misconceptions = [REPLAY_NOTE]
    extra["misconceptions"] = misconceptions
    if checked.stopped is not None and checked.stopped.kind == "protocol":
        # whatever it answered before the channel broke came from the same process: no check
        # keeps its points
        return report.all_failed("failing", f"not counted: {checked.stopped.message}",
                                 f"Your code broke the grading channel: "
                                 f"{checked.stopped.message}")
    shown = misconceptions if report.hint_step >= 2 else []   # the ladder's step 2
    lines = [f"{len(checked.failed)} of {len(checked.outputs)} checks fail."]
    lines += [f"Likely misconception: {m}" for m in shown]
    if misconceptions and not shown:
        lines.append(f"The pattern of failures is a known one: "
                     f"python -m graders hint {report.exercise.id} names it once you ask.")
    message = "\n".join(lines)
    tests = report.scored(checked.outputs)
    untouched = report.untouched
    if untouched:
        for test in tests:
            test.score = 0.0
        extra["untouched"] = True
        return report.result("not_attempted", tests, f"{untouched}\n\n{message}")
    first = next((t for t in tests if not t.passed), None)
    if first is not None and shown:  # once, on the first failure read
        first.output = f"{first.output}\nLikely misconception: {shown[0]}"
    return report.result("failing", tests, message)


def _code_is_shipped(exercise: Exercise, path: Path) -> bool:
    """The learner's file, read (never run) from `path`, still holds the stub's code: its
    fingerprint is the EXERCISE["stub"] a drafted bug hunt carries (the written answer and the
    metadata do not count)."""
    if not exercise.stub:
        return False
    try:
        if not path.is_file() or path.stat().st_size > FILE_LIMIT:
            return False
        source = path.read_text(encoding="utf-8")
    except (OSError, UnicodeError):
        return False
    return exercise.fingerprint(source) == exercise.stub


def _still_shipped(report: _Report) -> str:
    """The not-attempted text when the learner's function is still the shipped bug, by its
    code (`_code_is_shipped`) or by its behaviour (the suite's `untouched`); "" otherwise."""
    suite = report.suite
    if report.shipped:
        return (f"Not attempted yet: {suite.function} is still the code you were given, bug "
                "included. The checks below are your clues: which properties hold, which fail, "
                "and on what smallest input.")
    if suite.untouched is None:
        return ""
    try:
        untouched = suite.untouched(report.learner)
    except (LearnerProblem, LearnerStopped, Exception):
        untouched = False
    return suite.not_attempted_text if untouched else ""


def _reflection(exercise: Exercise, path: Path, extra: dict) -> str:
    """The exercise's written answer (ungraded): into extra_data; a reminder while empty."""
    spec = exercise.reflection
    if not spec:
        return ""
    try:
        answer = read_literal(path, spec["variable"], "")
    except Exception:  # an unreadable answer is reported as empty, never as a crash
        answer = ""
    # the instructor reads it in a terminal or a spreadsheet: shown as text, and bounded
    answer = bounded(escaped(answer.strip()), ANSWER_LIMIT) if isinstance(answer, str) else ""
    extra["reflection"] = {"variable": spec["variable"], "question": spec["question"],
                           "answer": answer}
    if answer:
        return f"Your answer to \"{spec['question']}\" is recorded for your instructor " \
               "(not graded)."
    return (f"Reminder: {spec['question']} Write one sentence in {spec['variable']} at the "
            "top of your file, ideally before you fix anything. It is not graded; your "
            "instructor reads it.")
