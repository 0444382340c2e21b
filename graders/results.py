"""Result types shared by every grader, and their Gradescope `results.json` form.

A test is one graded item (a property of a bughunt/completion exercise, or a predict-then-run
check). An exercise result carries a state that never blurs "nothing graded" into "fine":

    not_attempted  the stub is untouched (or raises NotImplementedError); nothing to credit
    failing        graded, and at least one test fails
    passing        graded, every test passes
    predicted      a prediction is committed, the run that settles it is still missing
    checked        the prediction was settled by a run (right or wrong: that is not a grade)
    error          could not be graded (broken environment or exercise; not the learner's doing)

Stdlib only (the CLI, the pytest entry and batch grading all use it).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

STATES = ("not_attempted", "failing", "passing", "predicted", "checked", "error")
COMPLETE_STATES = frozenset({"passing", "checked"})
STATE_LABELS = {"not_attempted": "not attempted", "failing": "failing", "passing": "passing",
                "predicted": "predicted", "checked": "checked", "error": "error"}
# The one scoring rule of the property graders, as the learner and the instructor read it.
SCORING_RULE = ("Scoring: the exercise's rubric gives points for understanding; an item counts "
                "when all its checks pass and the items it builds on are earned, so a check "
                "that many wrong functions pass earns nothing alone. A file that still behaves "
                "as the shipped stub is not attempted and earns nothing, though its report "
                "shows which checks already hold.")
TEST_OUTPUT_LIMIT = 3000   # characters per test output: a learner's print loop floods nothing
MESSAGE_LIMIT = 6000
# json_safe's bounds: far above a grader's own results (the autograder's whole report is one
# text of at most ~30,000 characters), far below what a forged record can hold
SAFE_DEPTH, SAFE_ITEMS, SAFE_TEXT = 32, 1000, 50_000


def bounded(text: str, limit: int) -> str:
    """text, cut to at most about `limit` characters with a note saying how much was cut."""
    text = str(text)
    if len(text) <= limit:
        return text
    cut = len(text) - limit
    return f"{text[:limit].rstrip()}\n… [{cut:,} more characters not shown]"


@dataclasses.dataclass
class TestResult:
    """One graded item. status is "passed" or "failed"; output is bounded."""
    name: str
    score: float
    max_score: float
    status: str
    output: str = ""

    __test__ = False  # not a pytest test class, despite the name

    def __post_init__(self) -> None:
        if self.status not in ("passed", "failed"):
            raise ValueError(f"test status must be 'passed' or 'failed', not {self.status!r}")
        self.output = bounded(self.output, TEST_OUTPUT_LIMIT)

    @property
    def passed(self) -> bool:
        return self.status == "passed"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class ExerciseResult:
    """The grade of one exercise: state, tests, data for the instructor, a learner message."""
    exercise: str
    state: str
    tests: list[TestResult]
    extra_data: dict = dataclasses.field(default_factory=dict)
    message: str = ""
    title: str = ""
    kind: str = ""
    max_points: float | None = None   # the exercise's points (defaults to the tests' sum)
    next_step: str = ""

    def __post_init__(self) -> None:
        if self.state not in STATES:
            raise ValueError(f"state must be one of {', '.join(STATES)}, not {self.state!r}")
        self.message = bounded(self.message, MESSAGE_LIMIT)

    @property
    def score(self) -> float:
        return round(sum(t.score for t in self.tests), 6)

    @property
    def max_score(self) -> float:
        if self.max_points is not None:
            return float(self.max_points)
        return round(sum(t.max_score for t in self.tests), 6)

    @property
    def passed(self) -> bool:
        """Complete: every graded item passes (predict: the prediction was settled)."""
        return self.state in COMPLETE_STATES

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 2 if self.state == "error" else 1

    @property
    def state_label(self) -> str:
        return STATE_LABELS[self.state]

    def summary(self) -> str:
        """One line: id, state and score."""
        detail = ""
        if self.tests and self.state in ("failing", "passing"):
            good = sum(t.passed for t in self.tests)
            detail = f", {good} of {len(self.tests)} rubric items earned"
        return (f"{self.exercise}: {self.state_label}{detail} "
                f"({_num(self.score)}/{_num(self.max_score)} points)")

    def report(self) -> str:
        """The learner-facing text: header, message, every test, the next step."""
        lines = [f"{self.exercise} — {self.title}" if self.title else self.exercise,
                 self.summary()]
        if self.message:
            lines += ["", self.message.rstrip()]
        if self.tests and not (len(self.tests) == 1 and self.tests[0].output.strip()
                               == self.message.strip()):
            lines.append("")
            previous = None
            for test in self.tests:
                # not attempted: a check that holds earned nothing, so it is not a "PASS"
                mark = ("holds" if self.state == "not_attempted" else "PASS") if test.passed \
                    else "FAIL"
                lines.append(f"  [{mark}] {test.name}  ({_num(test.score)}/"
                             f"{_num(test.max_score)})")
                if test.output and not test.passed:
                    text = test.output.rstrip()
                    shown = ["(the same as above)"] if text == previous else text.splitlines()
                    lines += ["         " + line if line else "" for line in shown]
                    previous = text
        if self.kind in ("bughunt", "completion") and self.state != "error":
            lines += ["", SCORING_RULE]
        if self.next_step:
            lines += ["", f"Next: {self.next_step}"]
        return "\n".join(lines).rstrip() + "\n"

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["score"], data["max_score"] = self.score, self.max_score
        return data

    @classmethod
    def from_dict(cls, data: dict) -> ExerciseResult:
        fields = {f.name for f in dataclasses.fields(cls)}
        kept = {k: v for k, v in data.items() if k in fields}
        kept["tests"] = [TestResult(**t) for t in data.get("tests", [])]
        return cls(**kept)


def json_safe(value: Any, depth: int = 0) -> Any:
    """`value` as strict JSON can hold it, whatever a submission put into it: every text valid
    UTF-8 (a lone surrogate, which a file name that is not UTF-8 decodes to, is written out as
    the six characters \\udcff), every number finite (NaN and the infinities as the strings
    "nan", "inf", "-inf"), and a record's forged nesting, lists and texts cut at SAFE_DEPTH
    levels, SAFE_ITEMS items and SAFE_TEXT characters. A grader's own results are far inside
    those bounds and come out unchanged."""
    if isinstance(value, str):
        return bounded(value.encode("utf-8", "backslashreplace").decode("utf-8"), SAFE_TEXT)
    if value is None or isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if depth >= SAFE_DEPTH:
        return "[nested too deeply: not shown]"
    if isinstance(value, dict):
        items = list(value.items())
        kept = {json_safe(k if isinstance(k, str) else str(k)): json_safe(v, depth + 1)
                for k, v in items[:SAFE_ITEMS]}
        if len(items) > SAFE_ITEMS:
            kept["…"] = f"{len(items) - SAFE_ITEMS:,} more entries not shown"
        return kept
    if isinstance(value, (list, tuple)):
        kept = [json_safe(v, depth + 1) for v in value[:SAFE_ITEMS]]
        return kept + ([f"… {len(value) - SAFE_ITEMS:,} more items not shown"]
                       if len(value) > SAFE_ITEMS else [])
    return json_safe(str(value))


def _num(value: float) -> str:
    return f"{value:g}"


def no_score(exercise: Any, message: str, state: str = "error", test_name: str | None = None,
             kind: str | None = None, **extra: Any) -> ExerciseResult:
    """The one result worth nothing: a single failed test carrying the exercise's full points
    as its maximum, so a total never shrinks when something could not be graded. `exercise`
    is an Exercise (or anything with its id, title, kind and points)."""
    ex_id = str(getattr(exercise, "id", exercise))
    title = str(getattr(exercise, "title", "") or "")
    points = float(getattr(exercise, "points", 1) or 1)
    kind = kind or str(getattr(exercise, "kind", "") or "")
    test = TestResult(test_name or f"{ex_id}: {title or 'grading'}", 0.0, points, "failed",
                      message)
    return ExerciseResult(ex_id, state, [test], {"kind": kind, **extra}, message, title, kind,
                          points)


def gradescope_results(results: list[ExerciseResult]) -> dict:
    """Gradescope's results.json: score, max_score, output, tests[], extra_data.

    An exercise that produced no tests (it could not be graded) still appears as one failed
    test worth its points, so max_score never shrinks when something breaks."""
    tests = []
    for result in results:
        items = result.tests or [TestResult(f"{result.exercise}: {result.title or 'grading'}",
                                            0.0, result.max_score, "failed", result.message)]
        for test in items:
            name = test.name if test.name.startswith(f"{result.exercise}") \
                else f"{result.exercise}: {test.name}"
            # Gradescope's status follows the points: below the maximum is "failed" (a check
            # that held in a not-attempted exercise earns nothing, so it is not "passed")
            status = "passed" if test.passed and test.score >= test.max_score else "failed"
            tests.append({"name": name, "score": test.score, "max_score": test.max_score,
                          "status": status, "output": test.output, "visibility": "visible"})
    done = sum(r.passed for r in results)
    output = "\n".join([f"{done} of {len(results)} exercises complete."]
                       + [r.summary() for r in results])
    return json_safe({
        "score": round(sum(r.score for r in results), 6),
        "max_score": round(sum(r.max_score for r in results), 6),
        "output": output,
        "output_format": "text",
        "visibility": "visible",
        "tests": tests,
        "extra_data": {r.exercise: {"state": r.state, "kind": r.kind, **r.extra_data}
                       for r in results},
    })



