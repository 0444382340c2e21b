"""What one grading reports: the ExerciseResult a run of a suite turns into.

`graders.properties.suite` runs the checks; this module turns their outcome (`Checked`) into
what the learner reads (`Report`): one test per rubric item, the diagnosis behind a failure
(`failing_result`, shown from the ladder's step 2), the ladder's help, what the learner's code
printed, the written answer (`read_reflection`, ungraded), and *not attempted* for a bug hunt
whose code or behaviour is still the shipped stub's (`code_is_shipped`, `still_shipped`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from graders.evaluator.errors import LearnerProblem, LearnerStopped
from graders.evaluator.process import FILE_LIMIT, Evaluator
from graders.evaluator.remote import RemoteFunction
from graders.evaluator.text import escaped
from graders.metadata import Exercise
from graders.metadata.files import read_literal
from graders.properties import rubric
from graders.properties.checks import GraderBug, PropertyFailure, Suite
from graders.properties.ladder import next_help
from graders.results import ExerciseResult, TestResult, bounded, quote_learner_output

# a stop's kind (LearnerStopped.kind) -> its flag in extra_data
STOP_FLAGS = {"timeout": "timed_out", "crashed": "crashed", "protocol": "protocol_error"}
ANSWER_LIMIT = 2000       # characters of the written answer kept for the instructor
REPLAY_NOTE = ("its answers change with how often or in what order it is called: a graded "
               "function keeps no state between calls and depends on its inputs only.")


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
class Report:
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
                               **{STOP_FLAGS[err.kind]: True})


@dataclasses.dataclass
class Checked:
    """The properties' outcome: each one's failure text (None: it passed), the keys that
    failed, and the stop that cut the run short (a hang, a crash, a broken channel), if any."""
    outputs: dict[str, str | None] = dataclasses.field(default_factory=dict)
    failed: list[str] = dataclasses.field(default_factory=list)
    stopped: LearnerStopped | None = None

def failing_result(report: Report, checked: Checked) -> ExerciseResult:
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


def code_is_shipped(exercise: Exercise, path: Path) -> bool:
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


def still_shipped(report: Report) -> str:
    """The not-attempted text when the learner's function is still the shipped bug, by its
    code (`code_is_shipped`) or by its behaviour (the suite's `untouched`); "" otherwise."""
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


def read_reflection(exercise: Exercise, path: Path, extra: dict) -> str:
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
