"""Batch grading of a class: `python -m graders grade-dir DIR [--json PATH] [--csv PATH]
[--gradebook PATH] [--workers N] [--timeout S] [--no-sandbox]`.

Every sub-folder of DIR is one learner's submission; a DIR that is itself one submission (it
holds an exercise file, `exercises/` or `.z2r/` directly) is graded alone, under its own name
(a regrade of one learner). What a submission holds, and how it is read, is intake.py's. The
harness's own exercise metadata and graders decide: the submission's files are only ever the
implementation or the record being graded.

Trust. This process never imports a submission. Code files are graded by `workers` trusted
worker processes, one task per submission; each task starts one evaluator child for that
submission alone, in a bubblewrap sandbox (graders/evaluator/sandbox.py: own user, PID, mount,
IPC and network namespaces, uid 65534, a read-only view of the Python environment, a private
scratch holding copies of that submission's files, memory, process and file-size limits), and
decides every verdict from the plain numbers the child returns. Without bwrap, grade-dir
refuses, unless --no-sandbox is given (then said in the summary and in every result).
Prediction records are plain JSON, read here from copies (a symlinked record is refused),
never by running anything. The JSON and the CSVs (the per-exercise summary and the gradebook,
one row per learner) are written atomically at the end of every run that started grading,
whatever a submission did.
"""

from __future__ import annotations

import collections
import concurrent.futures
import csv
import dataclasses
import io
import multiprocessing
import os
import re
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.evaluator import Limits, visible
from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.instructor.intake import intake, is_submission
from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.profiles import use_course_key
from graders.results import (
    COMPLETE_STATES,
    ExerciseResult,
    gradescope_results,
    json_safe,
    no_score,
)
from reference.atomic import write_json_atomic, write_text_atomic

DEFAULT_TIMEOUT_S = 30.0
CSV_COLUMNS = ("exercise", "kind", "title", "submissions", "complete", "complete_rate",
               "not_attempted", "failing", "passing", "predicted", "checked", "error",
               "timed_out", "mean_score", "max_score", "check_pass_rates",
               "top_misconceptions", "hint_levels", "predictions", "predictions_checked",
               "predictions_right", "first_predictions_right")
GRADEBOOK_FIRST = "student"   # the gradebook's first column: the submission folder's name

Say = Callable[[str], None]


class BatchError(Exception):
    """Bad usage or an environment that cannot grade (exit 2)."""


# ---- the class folder ------------------------------------------------------------------------
def submissions(directory: Path) -> list[Path]:
    """The submission folders of DIR (hidden ones skipped), in name order; [DIR] itself when
    DIR is one submission (is_submission)."""
    if not directory.is_dir():
        raise BatchError(f"{directory}: not a folder (grade-dir takes a folder holding one "
                         "sub-folder per submission, or one submission's folder)")
    found = sorted((p for p in directory.iterdir() if not p.name.startswith(".")
                    and p.is_dir() and not p.is_symlink()), key=lambda p: _natural(p.name))
    if is_submission(directory):
        # a class folder in which someone put an exercises/ folder or an exercise file would
        # otherwise be graded as one learner, with every learner's files found inside it
        learners = [p.name for p in found if p.name != "exercises" and is_submission(p)]
        if learners:
            shown = ", ".join(visible(n) for n in learners[:3]) + (", ..." if len(learners) > 3
                                                                   else "")
            raise BatchError(f"{directory} holds both one learner's files (an exercise file, "
                             f"exercises/ or .z2r/) and submission folders ({shown}); move "
                             "the loose files into a submission folder of their own, or grade "
                             "the one submission's folder alone")
        return [directory]
    if not found:
        raise BatchError(f"{directory} has no submission folders (one sub-folder per learner), "
                         "and no exercise file, exercises/ or .z2r/ of one learner either: "
                         "nothing to grade")
    return found


def _natural(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


# ---- code: each submission in its own sandboxed evaluator, driven by a trusted worker --------
def grade_code(submission: str, files: list[tuple[str, str, int, str]], root: str, sandbox: bool,
               timeout: float, time_limit: float | None,
               run_as: tuple[int, int] | None = None) -> list[dict]:
    """Runs in a worker process (trusted: it never imports the submission). Grades the
    submission's code files [(exercise id, path, hint step, path as shown)] with one
    evaluator child; each exercise must finish within `timeout` seconds of wall-clock time.
    `run_as`: without the sandbox, the (uid, gid) the child drops to (the fallback of
    graders/instructor/autograder_run.py)."""
    from graders.grading import Job, grade_files
    exercises = {e.id: e for e in find_exercises(Path(root))}
    jobs = [Job(exercises[ex_id], Path(path), visible(f"{submission}/{shown}"), "", ladder)
            for ex_id, path, ladder, shown in files]
    limits = Limits(call_s=time_limit or Limits.call_s, exercise_s=timeout,
                    run_as=None if sandbox else run_as)
    return [r.to_dict() for r in grade_files(jobs, sandbox=sandbox, limits=limits,
                                             time_limit=time_limit)]


def _worker_start() -> None:
    # The learner's own profile: seeded per exercise version, so a submission gets exactly the
    # examples and the verdict its author saw with `pytest -k EX` (no "passes locally, fails
    # in the grader").
    os.environ.setdefault("HYPOTHESIS_PROFILE", "learner")
    import torch
    torch.set_num_threads(1)


# ---- the whole class -------------------------------------------------------------------------
@dataclasses.dataclass
class ClassResults:
    exercises: list[Exercise]
    by_submission: dict[str, dict[str, ExerciseResult]]
    seconds: float

    def gradescope(self) -> dict:
        # a folder name that is not UTF-8 is a key with a lone surrogate: written out
        return {json_safe(name): gradescope_results([found[e.id] for e in self.exercises])
                for name, found in self.by_submission.items()}


def grade_class(directory: Path, *, root: Path = ROOT, workers: int | None = None,
                timeout: float | None = None, time_limit: float | None = None,
                sandbox: bool = True, say: Say = print,
                results: dict[str, dict[str, ExerciseResult]] | None = None,
                run_as: tuple[int, int] | None = None,
                sandbox_label: str | None = None, single: bool = False) -> ClassResults:
    """Grade every submission folder of `directory` (see the module docstring). `results`,
    when given, is filled in as grading goes (the caller writes it out whatever happens).
    `run_as` (without the sandbox): the uid and gid each evaluator child drops to;
    `sandbox_label`: how the verdicts were reached, for extra_data["sandbox"]; `single`:
    `directory` is one submission, whatever it holds (the Gradescope autograder's case)."""
    start = time.monotonic()
    folders, workers, timeout = _arguments(directory, workers, timeout, single=single)
    try:
        exercises = find_exercises(root)
    except MetadataError as err:
        raise BatchError(str(err)) from None
    if not exercises:
        raise BatchError(f"no exercises found under {root / 'exercises'}")
    results = {} if results is None else results
    code: dict[str, list[tuple[str, str, int, str]]] = {}
    # What the workers grade: each code file's bytes as intake read them (removed at the end,
    # or by the object's finalizer when grading stops early)
    snapshots = tempfile.TemporaryDirectory(prefix="z2r-intake-")
    for folder in folders:
        found = results.setdefault(folder.name, {})
        for exercise in exercises:
            try:
                job = intake(folder, exercise, Path(snapshots.name))
            except Exception as err:  # a submission shaped in a way nobody foresaw: its verdict
                job = no_score(exercise, f"reading this submission broke ({type(err).__name__}:"
                                   f" {visible(str(err))}); graded 0, review it by hand")
            if isinstance(job, ExerciseResult):
                found[exercise.id] = job
            else:
                code.setdefault(folder.name, []).append(job)
    done = [0]

    def finished(name: str) -> None:
        done[0] += 1
        say(f"[{done[0]}/{len(folders)}] {submission_line(name, exercises, results[name])}")

    for folder in folders:
        if folder.name not in code:
            finished(folder.name)
    _run_pool(code, exercises, results, root=root, workers=workers, timeout=timeout,
              time_limit=time_limit, sandbox=sandbox, finished=finished, run_as=run_as)
    snapshots.cleanup()
    label = sandbox_label or ("bubblewrap" if sandbox else "none (--no-sandbox)")
    for folder in folders:  # extra_data says how each verdict was reached
        for result in results[folder.name].values():
            result.extra_data["sandbox"] = label
    return ClassResults(exercises, results, time.monotonic() - start)


def _arguments(directory: Path, workers: int | None, timeout: float | None, *,
               single: bool = False) -> tuple[list[Path], int, float]:
    """The submission folders, the worker count and the timeout, or the BatchError that says
    which argument is wrong (checked before anything else, the sandbox included)."""
    directory = Path(directory).resolve()
    if single and not directory.is_dir():
        raise BatchError(f"{directory}: not a folder")
    folders = [directory] if single else submissions(directory)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise BatchError("--workers must be at least 1")
    timeout = DEFAULT_TIMEOUT_S if timeout is None else timeout
    if not timeout > 0:
        raise BatchError("--timeout must be a positive number of seconds")
    return folders, workers, timeout


def _run_pool(code: dict[str, list[tuple[str, str, int, str]]], exercises: list[Exercise],
              results: dict[str, dict[str, ExerciseResult]], *, root: Path, workers: int,
              timeout: float, time_limit: float | None, sandbox: bool,
              finished: Callable[[str], None], run_as: tuple[int, int] | None = None) -> None:
    """Grade the code files, one task per submission, in `workers` trusted processes.

    Submissions graded side by side share the machine, so one of them can starve another of
    CPU until it times out, or (unsandboxed, or through the kernel's OOM killer) kill the
    worker process that other tasks were waiting in. So a submission that timed out beside
    others, or whose worker died, is graded again afterwards alone, and that verdict is the
    one kept (extra_data["graded_alone"]). Alone, a submission can only hurt itself: one
    whose worker dies then is an error verdict, for review by hand."""
    context = multiprocessing.get_context("forkserver")
    # The workers fork from a server that has imported torch and the graders once, instead of
    # each importing them again (~2 s of CPU a worker). Nothing of a submission is loaded
    # there: the server starts before any grading.
    context.set_forkserver_preload(["torch", "graders.grading"])
    by_id = {e.id: e for e in exercises}

    def run(names: list[str], size: int, alone: bool) -> list[str]:
        """Grade `names` in a pool of `size`; the names to grade again alone."""
        again = []
        with concurrent.futures.ProcessPoolExecutor(size, mp_context=context,
                                                    initializer=_worker_start) as pool:
            futures = {pool.submit(grade_code, name, code[name], str(root), sandbox, timeout,
                                   time_limit, run_as): name for name in names}
            for future in concurrent.futures.as_completed(futures):
                name = futures[future]
                try:
                    graded = [ExerciseResult.from_dict(d) for d in future.result()]
                except concurrent.futures.process.BrokenProcessPool:
                    if not alone:
                        again.append(name)
                        continue
                    graded = [no_score(by_id[ex_id], "the grading worker for this "
                                           "submission died, also when it was graded alone; "
                                           "graded 0, review it by hand")
                              for ex_id, *_ in code[name]]
                except Exception as err:  # the grader itself broke: an error verdict
                    graded = [no_score(by_id[ex_id], f"grading broke ({type(err).__name__}:"
                                           f" {err}); graded 0, review it by hand")
                              for ex_id, *_ in code[name]]
                for (ex_id, *_), result in zip(code[name], graded, strict=True):
                    results[name][ex_id] = result
                    if alone:
                        result.extra_data["graded_alone"] = True
                if not alone and size > 1 and len(names) > 1 and \
                        any(r.extra_data.get("timed_out") for r in graded):
                    again.append(name)
                    continue
                finished(name)
        return again

    for name in run(list(code), workers, alone=False):
        run([name], 1, alone=True)


def submission_line(name: str, exercises: list[Exercise],
                    found: dict[str, ExerciseResult]) -> str:
    score = sum(found[e.id].score for e in exercises)
    total = sum(found[e.id].max_score for e in exercises)
    parts = []
    for e in exercises:
        r = found[e.id]
        note = " (timed out)" if r.extra_data.get("timed_out") else \
            " (crashed)" if r.extra_data.get("crashed") else ""
        parts.append(f"{e.id} {r.state_label}{note}")
    return f"{visible(name)}: {score:g}/{total:g} — " + ", ".join(parts)


# ---- the summary -----------------------------------------------------------------------------
def _percent(part: int, whole: int) -> str:
    return f"{100 * part / whole:.0f}%" if whole else ""


def summary_rows(results: ClassResults) -> list[dict]:
    """One row per exercise: states, pass rates per check, misconceptions, predictions."""
    rows = []
    for exercise in results.exercises:
        graded = [found[exercise.id] for found in results.by_submission.values()]
        states = collections.Counter(r.state for r in graded)
        complete = sum(r.state in COMPLETE_STATES for r in graded)
        row: dict[str, Any] = {
            "exercise": exercise.id, "kind": exercise.kind, "title": exercise.title,
            "submissions": len(graded), "complete": complete,
            "complete_rate": _percent(complete, len(graded)),
            **{s: states.get(s, 0) for s in ("not_attempted", "failing", "passing",
                                               "predicted", "checked", "error")},
            "timed_out": sum(bool(r.extra_data.get("timed_out")) for r in graded),
            "mean_score": round(sum(r.score for r in graded) / len(graded), 3) if graded else 0,
            "max_score": exercise.points,
        }
        # Only results the property checks produced (not a crash, a timeout, a missing file).
        attempted = [r for r in graded if r.state in ("failing", "passing")
                     and r.extra_data.get("failed_checks") is not None]
        if exercise.kind != "predict":
            passes: dict[str, list[int]] = {}
            for r in attempted:
                for t in r.tests:
                    passes.setdefault(t.name, [0, 0])
                    passes[t.name][0] += t.passed
                    passes[t.name][1] += 1
            row["check_pass_rates"] = "; ".join(f"{name} {_percent(p, n)}"
                                                for name, (p, n) in passes.items())
            seen = collections.Counter(m for r in graded
                                       for m in r.extra_data.get("misconceptions", []) or [])
            row["top_misconceptions"] = " | ".join(f"{m} ({n})" for m, n in seen.most_common(3))
            levels = collections.Counter(r.extra_data.get("hint_level") for r in graded
                                         if isinstance(r.extra_data.get("hint_level"), int))
            row["hint_levels"] = "; ".join(f"step {k}: {n}" for k, n in sorted(levels.items()))
        else:
            predictions = collections.Counter(r.extra_data.get("prediction") for r in graded
                                              if r.extra_data.get("prediction"))
            checked = [r for r in graded if r.state == "checked"]
            row["predictions"] = "; ".join(f"{c} {n}" for c, n in sorted(predictions.items()))
            row["predictions_checked"] = len(checked)
            row["predictions_right"] = sum(r.extra_data.get("correct") is True for r in checked)
            row["first_predictions_right"] = sum(r.extra_data.get("first_correct") is True
                                                 for r in checked)
        rows.append({c: row.get(c, "") for c in CSV_COLUMNS})
    return rows


def gradebook_columns(exercises: list[Exercise]) -> tuple[str, ...]:
    return (GRADEBOOK_FIRST, *(e.id for e in exercises), "total")


def _cell(text: str) -> str:
    """A folder name as a spreadsheet shows it: its control characters written out (a bare
    carriage return would start a new row for some readers), and one starting with =, +, -,
    @ or a tab, which a spreadsheet would read as a formula, with a leading apostrophe (what
    spreadsheets take as "text")."""
    text = visible(text)
    return f"'{text}" if text[:1] in ("=", "+", "-", "@", "\t") else text


def gradebook_rows(results: ClassResults) -> list[dict]:
    """One row per learner (in submission order): the folder's name, the points of each
    exercise, and the total; what a spreadsheet or an LMS grade import reads."""
    rows = []
    for name, found in results.by_submission.items():
        row: dict[str, Any] = {GRADEBOOK_FIRST: _cell(name)}
        for exercise in results.exercises:
            row[exercise.id] = f"{found[exercise.id].score:g}"
        row["total"] = f"{round(sum(found[e.id].score for e in results.exercises), 6):g}"
        rows.append(row)
    return rows


def write_csv_atomic(path: Path, rows: list[dict],
                     columns: tuple[str, ...] = CSV_COLUMNS) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, text.getvalue())


def summary_text(rows: list[dict]) -> str:
    lines = []
    for row in rows:
        # every submission in exactly one of the counts: complete, not attempted, ..., error
        line = (f"{row['exercise']} ({row['kind']}): {row['complete']} of {row['submissions']} "
                f"complete ({row['complete_rate']}); not attempted {row['not_attempted']}, ")
        if row["kind"] == "predict":
            line += (f"predicted but not checked {row['predicted']}, error {row['error']}; "
                     f"predictions {row['predictions'] or 'none'}, right "
                     f"{row['predictions_right']} of {row['predictions_checked']} checked")
        else:
            line += (f"failing {row['failing']} (timed out {row['timed_out']}), "
                     f"error {row['error']}")
            if row["top_misconceptions"]:
                line += f"\n    most often: {row['top_misconceptions']}"
        lines.append(line)
    return "\n".join(lines)


def _writable(target: Path) -> str:
    """'' when a file can be written at `target` (checked before grading starts), else why."""
    if target.is_dir():
        return f"{target} is a folder; give a file name"
    if not target.parent.is_dir():
        return f"{target}: its folder does not exist"
    try:
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}."):
            pass
    except OSError as err:
        return f"{target}: cannot write there ({err.strerror})"
    return ""


def _beside_json(json_path: str | None, suffix: str) -> Path:
    """NAME-<suffix>.csv beside --json NAME.json, else grade-dir-<suffix>.csv here."""
    if json_path:
        return Path(json_path).with_name(f"{Path(json_path).stem}-{suffix}.csv")
    return Path(f"grade-dir-{suffix}.csv")


def grade_dir_command(directory: Path, *, root: Path = ROOT, json_path: str | None = None,
                      csv_path: str | None = None, workers: int | None = None,
                      timeout: float | None = None, time_limit: float | None = None,
                      no_sandbox: bool = False, say: Say = print,
                      gradebook_path: str | None = None) -> int:
    """The CLI command: grade, write the JSON and the CSVs, print the summary. Exit 0 when
    every item of every submission is complete, 1 otherwise (BatchError: exit 2). The JSON
    and the CSVs are written at the end of every run that started grading, whatever a
    submission did."""
    csv_target = Path(csv_path) if csv_path else _beside_json(json_path, "summary")
    book_target = Path(gradebook_path) if gradebook_path else _beside_json(json_path,
                                                                            "gradebook")
    targets = ([Path(json_path)] if json_path else []) + [csv_target, book_target]
    if len({t.resolve() for t in targets}) < len(targets):
        raise BatchError("--json, --csv and --gradebook must be three different files")
    for target in targets:
        problem = _writable(target)
        if problem:
            raise BatchError(problem)
    _arguments(directory, workers, timeout)  # a wrong argument is said before a missing sandbox
    missing = sandbox_unavailable()
    if missing and not no_sandbox:
        raise BatchError(f"grade-dir runs every submission in a sandbox, and {missing}; "
                         "or pass --no-sandbox to grade without one (said in every result)")
    if no_sandbox:
        say("WARNING: --no-sandbox: submissions run unconfined, as this user")
    # examples drawn from the course's key, which learners' checkouts do not hold
    use_course_key(root)
    partial: dict[str, dict[str, ExerciseResult]] = {}
    results: ClassResults | None = None
    try:
        results = grade_class(directory, root=root, workers=workers, timeout=timeout,
                              time_limit=time_limit, sandbox=not no_sandbox, say=say,
                              results=partial)
    finally:
        if results is None and partial:  # interrupted: what was graded, the rest an error
            results = _interrupted(partial, root)
        if results is not None:
            rows = summary_rows(results)
            try:
                if json_path:
                    write_json_atomic(Path(json_path), results.gradescope())
                write_csv_atomic(csv_target, rows)
                write_csv_atomic(book_target, gradebook_rows(results),
                                 gradebook_columns(results.exercises))
            except OSError as err:
                raise BatchError(f"cannot write the results: {err}") from None
    say("")
    say(summary_text(rows))
    if no_sandbox:
        say("Graded WITHOUT a sandbox (--no-sandbox).")
    count = len(results.by_submission)
    say(f"\nGraded {count} submission(s) in {results.seconds:.1f} s; summary: {csv_target}; "
        f"gradebook: {book_target}"
        + (f"; Gradescope results: {json_path}" if json_path else ""))
    complete = all(r.passed for found in results.by_submission.values() for r in found.values())
    return 0 if complete else 1


def _interrupted(partial: dict[str, dict[str, ExerciseResult]], root: Path) -> ClassResults:
    exercises = find_exercises(root)
    for found in partial.values():
        for exercise in exercises:
            if exercise.id not in found:
                found[exercise.id] = no_score(exercise, "grading was interrupted before "
                                                  "this exercise was graded")
    return ClassResults(exercises, partial, 0.0)
