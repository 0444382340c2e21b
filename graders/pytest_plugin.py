"""The learner's entry: `pytest -k ex3` at the repository root.

The root conftest imports these hooks. Every exercise file under exercises/suggested/ and
exercises/promoted/ becomes one test item named after its id (node id
`exercises/suggested/ex3_bughunt_forward_noise.py::ex3`), whatever its kind, so `-k ex3` selects
exactly ex3, wherever it sits. Running the item calls `graders.grade`, the same entry point as
the CLI; the item passes only when the exercise is complete (passing, or a settled
prediction): not attempted, failing and "could not be graded" all fail, never skip.

Collection reads metadata only (no torch): deselected exercises cost nothing.
"""

from __future__ import annotations

import atexit
import logging
import os
import re
import sys
from pathlib import Path
from typing import Any

import pytest

from graders.metadata import STATUSES, Exercise, MetadataError, find_exercises


class ExerciseNotComplete(Exception):
    """Raised by an exercise item whose result is not complete; carries the result."""

    def __init__(self, result: Any):
        super().__init__(result.summary())
        self.result = result


class ExerciseCannotRun(Exception):
    """Metadata or harness trouble: reported as a clear failure, not a traceback."""


def _is_exercise_file(file_path: Path, root: Path) -> bool:
    return file_path.suffix == ".py" and file_path.parent.name in STATUSES \
        and file_path.parent.parent == root / "exercises" and file_path.name.startswith("ex")


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    root = Path(parent.config.rootpath)
    if _is_exercise_file(Path(file_path), root):
        return ExerciseFile.from_parent(parent, path=Path(file_path))
    return None


_FOUND = pytest.StashKey[tuple]()
_GRADED = pytest.StashKey[list]()
_STATUS = pytest.StashKey[int]()
_ENDS_NOW = pytest.StashKey[int]()
_UNMATCHED = pytest.StashKey[str]()
_STARTED = pytest.StashKey[dict]()
_SPARE = pytest.StashKey[object]()


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """Once `-k` has chosen, start the evaluator child of every selected code exercise: its
    torch import then overlaps this process's own (the learner's wait is the longer of the
    two, not their sum)."""
    _exactly_the_named_exercise(config, items)
    _say_when_nothing_matched(config, items)
    spare = config.stash.get(_SPARE, None)
    config.stash[_SPARE] = None
    started = config.stash.setdefault(_STARTED, {})
    for item in items:
        exercise = getattr(item, "exercise", None)
        if exercise is not None and exercise.kind != "predict" and not \
                config.option.collectonly:
            from graders.grading import prepare_evaluator
            try:
                started[item.nodeid] = prepare_evaluator(exercise, spare)
            except OSError:  # grade() starts its own and reports the trouble
                pass
            spare = None
    if spare is not None:
        spare.close()


def _exactly_the_named_exercise(config: pytest.Config, items: list[pytest.Item]) -> None:
    """`pytest -k ex1` means ex1: pytest's -k matches substrings, so without this it would
    grade ex10, ex11, ... too once the generator has drafted them."""
    named = re.fullmatch(r"\s*(ex[0-9]+)\s*", config.option.keyword or "")
    if not named:
        return
    others = [item for item in items
              if getattr(item, "exercise", None) is not None and item.exercise.id != named[1]]
    if others:
        config.hook.pytest_deselected(items=others)
        items[:] = [item for item in items if item not in others]


def _say_when_nothing_matched(config: pytest.Config, items: list[pytest.Item]) -> None:
    """`pytest -k ex03` selects nothing: pytest's own "0 selected" (exit 5) does not say why,
    so the summary names the ids there are (and a missing file's way back)."""
    keyword = (config.option.keyword or "").strip()
    if not keyword or _FOUND not in config.stash or any(
            getattr(item, "exercise", None) is not None for item in items):
        return
    exercises, _ = config.stash[_FOUND]
    ids = [e.id for e in exercises]
    lines = [f"No exercise matches -k {keyword!r}: the exercise ids are "
             f"{', '.join(ids) or 'none (exercises/ is empty)'}"
             + (f" (e.g. pytest -k {ids[0]})." if ids else ".")]
    named = re.fullmatch(r"\s*ex0*([0-9]+)\s*", keyword, re.I)
    if named:
        wanted = f"ex{int(named[1])}"
        from graders.learner import find_entry, missing_text
        try:
            entry = find_entry(Path(config.rootpath), wanted)
        except MetadataError:
            entry = None
        if entry is not None and entry.missing:
            lines.append(missing_text(Path(config.rootpath), entry))
        elif wanted in ids and wanted != keyword:
            lines.append(f"Did you mean:  pytest -k {wanted}")
    config.stash[_UNMATCHED] = "\n".join(lines)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config.stash[_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    for evaluator in config.stash.get(_STARTED, {}).values():  # never run (-x, Ctrl-C)
        evaluator.close()
    if config.stash.get(_SPARE, None) is not None:
        config.stash[_SPARE].close()
    if "graders.predict.definition" in sys.modules:   # the children that judged a run
        sys.modules["graders.predict.definition"].close_all()
    if config.stash.get(_GRADED, None) and _STATUS in config.stash:
        config.stash[_ENDS_NOW] = config.stash[_STATUS]   # every session hook has run


def _end_now(config: pytest.Config) -> None:
    """The end of a learner's run without the interpreter's teardown: once every session
    hook has run without raising, what is left is Python tearing torch down, ~0.15 s of the
    learner's wait after the verdict is on the screen (its objects frozen, graders.grading).

    Registered at configure, so that the atexit handlers registered later (torch's own) run
    before it; of those registered earlier it does what matters (the log handlers' and the
    streams' flush); the rest are the standard library's teardown (weakref finalizers:
    torch's operator libraries); every evaluator child has been closed by then
    (pytest_unconfigure). Only for the process's own command line, never a pytest run inside
    another (pytester), whose status is not the process's."""
    status = config.stash.get(_ENDS_NOW, None)
    if status is None:
        return   # a hook raised, or nothing was graded: Python ends as usual
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(status)


def _discovered(config: pytest.Config) -> tuple[list[Exercise], str]:
    """find_exercises once per session (every exercise file asks)."""
    if _FOUND not in config.stash:
        try:
            config.stash[_FOUND] = (find_exercises(Path(config.rootpath)), "")
        except MetadataError as err:
            config.stash[_FOUND] = ([], str(err))
    return config.stash[_FOUND]


def _grades_exercises(config: pytest.Config) -> bool:
    """A learner's run: `pytest [-k EX]` at the root, or naming an exercise file or folder."""
    root = Path(config.rootpath)
    args = [Path(a.split("::")[0]) for a in config.args] or [root / "exercises"]
    exercises = (root / "exercises").resolve()
    return not config.option.collectonly and all(
        (p if p.is_absolute() else Path(config.invocation_params.dir) / p).resolve()
        .is_relative_to(exercises) for p in args)


class ExerciseFile(pytest.File):
    def collect(self) -> Any:
        exercises, problem = _discovered(self.config)
        if problem:
            exercise = None
        else:
            problem = ""
            matches = [e for e in exercises if e.path.resolve() == self.path.resolve()]
            exercise = matches[0] if matches else None
            if exercise is None:
                problem = f"{self.path.name} is not an exercise (no valid EXERCISE metadata)"
        name = self.path.name.split("_", 1)[0]
        yield ExerciseItem.from_parent(self, name=exercise.id if exercise else name,
                                       exercise=exercise, problem=problem)


class ExerciseItem(pytest.Item):
    def __init__(self, *, exercise: Exercise | None, problem: str, **kwargs: Any):
        super().__init__(**kwargs)
        self.exercise = exercise
        self.problem = problem
        if exercise is not None:
            self.add_marker(exercise.kind)
        self.user_properties.append(("exercise", self.name))

    def runtest(self) -> None:
        if self.exercise is None:
            raise ExerciseCannotRun(self.problem)
        from graders import verdicts
        from graders.grading import GraderUnavailable, UsageError, grade
        from graders.metadata import ExerciseNotFound
        code = self.exercise.kind != "predict"
        digest = verdicts.file_digest(self.exercise.path) if code else None
        try:
            result = grade(self.exercise, evaluator=self.config.stash.get(_STARTED, {}).pop(
                self.nodeid, None))
        except (GraderUnavailable, UsageError, ExerciseNotFound, MetadataError) as err:
            raise ExerciseCannotRun(f"{self.name} could not be graded: {err}") from None
        except Exception as err:  # profile errors and the like: the environment, not the learner
            raise ExerciseCannotRun(f"{self.name} could not be graded: "
                                    f"{type(err).__name__}: {err}") from None
        if code:  # `python -m graders status` then knows this verdict without regrading
            verdicts.remember(self.exercise, result, None, None, digest)
        self.config.stash.setdefault(_GRADED, []).append(result)
        self.user_properties.append(("state", result.state))
        self.user_properties.append(("score", f"{result.score:g}/{result.max_score:g}"))
        if not result.passed:
            raise ExerciseNotComplete(result)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> Any:
        if isinstance(excinfo.value, ExerciseNotComplete):
            from graders.terminal import report_text
            result = excinfo.value.result
            return _ExerciseReport(report_text(result), result.summary())
        if isinstance(excinfo.value, ExerciseCannotRun):
            return _ExerciseReport(f"{excinfo.value}\n", str(excinfo.value).splitlines()[0])
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Path, int, str]:
        title = f": {self.exercise.title}" if self.exercise else ""
        return self.path, 0, f"{self.name}{title}"


class _ExerciseReport:
    """The report as pytest prints it, with `summary` on the short "FAILED ... - " line: a
    failure's long representation as pytest's reports use one (`toterminal` writes it,
    `reprcrash.message` is the short line's text, str() is the text: junit XML, xdist)."""

    def __init__(self, text: str, summary: str):
        self.text = text
        self.reprcrash = _Crash(summary)

    def toterminal(self, tw: Any) -> None:
        for line in self.text.rstrip().splitlines():
            tw.line(line)

    def __str__(self) -> str:
        return self.text


class _Crash:
    def __init__(self, message: str):
        self.message = message
        self.path, self.lineno = "", 0


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int,
                            config: pytest.Config) -> None:
    """One line per graded exercise, and what a passing run would otherwise hide (the
    reminder to write the one-sentence answer)."""
    results = config.stash.get(_GRADED, [])
    unmatched = config.stash.get(_UNMATCHED, "")
    if unmatched:
        terminalreporter.section("exercises")
        for line in unmatched.splitlines():
            terminalreporter.write_line(line)
    if not results:
        return
    terminalreporter.section("exercises")
    for result in results:
        terminalreporter.write_line(result.summary())
        reminder = next((part for part in result.message.split("\n\n")
                         if part.startswith("Reminder:")), "")
        if result.passed and reminder:
            terminalreporter.write_line(f"  {reminder}")
    passed = [r for r in results if r.passed]
    if passed:  # the loop closes: the model answer, then the next exercise (or the total)
        for line in _closing(config, results, passed).splitlines():
            terminalreporter.write_line(line)


def _closing(config: pytest.Config, results: list, passed: list) -> str:
    from graders import learner
    from graders.grading import grade
    from graders.terminal import plain_math
    root = Path(config.rootpath)
    try:
        rows = learner.rows_for(root, grade, None, {r.exercise: r for r in results})
    except Exception as err:  # the next step is a courtesy; its trouble never fails a run
        return f"(the next step could not be worked out: {type(err).__name__}: {err})"
    if len(results) == 1:
        exercise = next(e for e in _discovered(config)[0] if e.id == passed[0].exercise)
        return plain_math("\n" + learner.closing_text(root, exercise, rows))
    return plain_math("\n" + learner.after_pass(root, rows))


def pytest_configure(config: pytest.Config) -> None:
    from graders import environment_problem
    problem = environment_problem()
    if problem:
        raise pytest.UsageError(problem)
    if _grades_exercises(config):
        if tuple(config.invocation_params.args) == tuple(sys.argv[1:]):
            atexit.register(_end_now, config)   # the process's own command line only
        from graders.evaluator.process import Evaluator
        try:   # the child imports torch while pytest collects
            config.stash[_SPARE] = Evaluator()
        except OSError:
            pass
    for kind in ("predict", "bughunt", "completion"):
        config.addinivalue_line("markers", f"{kind}: a {kind} exercise (graders.pytest_plugin)")
    from graders.profiles import ProfileError, activate_from_env
    try:
        activate_from_env()
    except ProfileError as err:
        raise pytest.UsageError(str(err)) from None
