"""Batch grading of a class: `python -m graders grade-dir DIR [--json PATH] [--csv PATH]
[--gradebook PATH] [--journal PATH] [--resume] [--workers N] [--timeout S] [--no-sandbox]
[--roster FILE] [--lms canvas] [--lms-csv PATH] [--only NAME...] [--shard K/N]`. The class's
files are written by gradebook.py, the roster read by roster.py, a shard's share chosen by
shards.py (merge.py joins the shards).

Every sub-folder of DIR is one learner's submission; a DIR that is itself one submission (it
holds an exercise file, `exercises/` or `.z2r/` directly) is graded alone, under its own name
(a regrade of one learner). What a submission holds, and how it is read (every upload shape,
the same as the Gradescope runner's; a record judged on the grader's own runs), is intake.py's. The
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
never by running anything. Each submission is appended to the journal (journal.py) the moment
it is graded; the JSON and the CSVs (the per-exercise summary and the gradebook, one row per
learner) are built from it and written atomically at the end of every run that started
grading, whatever a submission did, and on Ctrl-C, SIGTERM or SIGHUP, which stop the workers
and their evaluators first. A worker whose grade-dir died (SIGKILL, the OOM killer) stops on
its own; `--resume` grades only what the journal lacks.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import hashlib
import multiprocessing
import os
import re
import select
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graders.evaluator import Limits, escaped
from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.instructor import gradebook, journal
from graders.instructor.gradebook import gradebook_columns, gradebook_rows  # noqa: F401
from graders.instructor.intake import intake, is_submission
from graders.instructor.roster import RosterCheck, RosterError, check_roster, read_roster
from graders.instructor.shards import ShardError, parse_shard, shard_entry, shard_of
from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.profiles import grading_key, keeps_the_key, use_course_key
from graders.results import (
    COMPLETE_STATES,
    ExerciseResult,
    gradescope_results,
    no_score,
    result_key,
)
from reference.atomic import write_text_atomic

DEFAULT_TIMEOUT_S = 30.0
CSV_COLUMNS = ("exercise", "kind", "title", "submissions", "complete", "complete_rate",
               "not_attempted", "failing", "passing", "predicted", "checked", "error",
               "timed_out", "mean_score", "max_score", "check_pass_rates",
               "top_misconceptions", "hint_levels", "predictions", "predictions_checked",
               "predictions_right", "first_predictions_right", "claimed_runs_disagree")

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
            shown = ", ".join(escaped(n) for n in learners[:3]) + (", ..." if len(learners) > 3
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
    jobs = [Job(exercises[ex_id], Path(path), escaped(f"{submission}/{shown}"), "", step)
            for ex_id, path, step, shown in files]
    limits = Limits(call_s=time_limit or Limits.call_s, exercise_s=timeout,
                    run_as=None if sandbox else run_as)
    try:
        return [r.to_dict() for r in grade_files(jobs, sandbox=sandbox, limits=limits,
                                                 time_limit=time_limit)]
    except SystemExit:
        # told to stop (_worker_stop): the evaluator child was stopped on the way out; end
        # this worker now, or the pool's loop would wait for a next task that never comes
        os._exit(WORKER_STOPPED)


WORKER_STOPPED = 143   # a worker's exit status when it was stopped (128 + SIGTERM)
WORKER_GRACE_S = 10.0  # how long a stopped worker may take to stop its evaluator child


def _worker_start(parent: int) -> None:
    # The learner's own profile: seeded per exercise version, so a submission gets exactly the
    # examples and the verdict its author saw with `pytest -k EX` (no "passes locally, fails
    # in the grader").
    os.environ.setdefault("HYPOTHESIS_PROFILE", "learner")
    # grade-dir alone decides when to stop: a Ctrl-C reaches the whole terminal group, and a
    # worker that died of it would look like a broken worker; grade-dir then stops the
    # workers with SIGTERM, which unwinds each one's evaluator (its child and cgroups).
    signal.signal(signal.SIGINT, lambda signum, frame: None)
    signal.signal(signal.SIGTERM, _worker_stop)
    sys.unraisablehook = _stop_not_lost
    threading.Thread(target=_stop_when_gone, args=(parent,), daemon=True).start()
    import torch
    torch.set_num_threads(1)


def _worker_stop(signum: int, frame: Any) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: the unwinding is not cut short
    raise SystemExit(WORKER_STOPPED)


def _stop_not_lost(unraisable: Any, default: Callable[[Any], None] = sys.unraisablehook) -> None:
    """A stop raised where Python ignores exceptions (an at-fork hook of logging runs at
    every fork of an evaluator child, a finalizer) would be printed and lost: it is raised
    again a moment later instead."""
    if isinstance(unraisable.exc_value, SystemExit) and \
            unraisable.exc_value.code == WORKER_STOPPED:
        signal.signal(signal.SIGTERM, _worker_stop)
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
        return
    default(unraisable)


def _stop_when_gone(parent: int) -> None:
    """In a worker: when grade-dir's process ends, however it ended (SIGKILL, the OOM
    killer), stop this worker as grade-dir would have; it ends anyway after the grace.
    Without this, a worker of a killed grade-dir kept grading and then waited forever, and
    kept the forkserver (which lives while a worker holds its pipe) alive with it."""
    try:
        watched = os.pidfd_open(parent)
        select.select([watched], [], [])
    except OSError:  # no pidfd (an old kernel): look once a second
        while _alive(parent):
            time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(WORKER_GRACE_S)
    os._exit(WORKER_STOPPED)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---- the whole class -------------------------------------------------------------------------
@dataclasses.dataclass
class ClassResults:
    exercises: list[Exercise]
    by_submission: dict[str, dict[str, ExerciseResult]]
    seconds: float

    def complete(self) -> bool:
        """Every item of every submission complete (grade-dir's exit 0)."""
        return all(r.passed for found in self.by_submission.values() for r in found.values())

    def gradescope(self) -> dict:
        # distinct folders, distinct keys: a name that is not UTF-8 is written out
        return {result_key(name): gradescope_results([found[e.id] for e in self.exercises])
                for name, found in self.by_submission.items()}


Graded = Callable[[str, dict[str, ExerciseResult]], None]


def grade_class(directory: Path, *, root: Path = ROOT, workers: int | None = None,
                timeout: float | None = None, time_limit: float | None = None,
                sandbox: bool = True, say: Say = print,
                results: dict[str, dict[str, ExerciseResult]] | None = None,
                run_as: tuple[int, int] | None = None,
                sandbox_label: str | None = None, single: bool = False,
                previous: dict[str, dict[str, ExerciseResult]] | None = None,
                on_graded: Graded | None = None,
                chosen: Callable[[str], bool] | None = None) -> ClassResults:
    """Grade every submission folder of `directory` (see the module docstring). `results`,
    when given, is filled in as grading goes. `run_as` (without the sandbox): the uid and gid
    each evaluator child drops to; `sandbox_label`: how the verdicts were reached, for
    extra_data["sandbox"]; `single`: `directory` is one submission, whatever it holds (the
    Gradescope autograder's case). `previous`: results by result_key of submissions graded
    before (a resumed run's journal), taken as they are; `on_graded(name, results)` is called
    the moment a submission's final verdicts are known (grade-dir's journal). `chosen(name)`:
    whether this run grades the folder `name` (a shard's share, --only's names); the others
    are left out of the results."""
    start = time.monotonic()
    folders, workers, timeout = _arguments(directory, workers, timeout, single=single)
    folders = [f for f in folders if chosen is None or chosen(f.name)]
    exercises = class_exercises(root)
    results = {} if results is None else results
    previous = previous or {}
    label = sandbox_label or ("bubblewrap" if sandbox else "none (--no-sandbox)")
    # What the workers grade: each code file's bytes as intake read them (removed at the end,
    # or by the object's finalizer when grading stops early)
    snapshots = tempfile.TemporaryDirectory(prefix="z2r-intake-")
    code = _take_in(folders, exercises, previous, results, Path(snapshots.name))
    done = [sum(result_key(f.name) in previous for f in folders)]
    if done[0]:
        say(f"{done[0]} of {len(folders)} submission(s) were graded before (the journal); "
            f"grading the other {len(folders) - done[0]}")

    def finished(name: str) -> None:
        for result in results[name].values():  # extra_data says how each verdict was reached
            result.extra_data["sandbox"] = label
        if on_graded is not None:
            on_graded(name, results[name])
        done[0] += 1
        say(f"[{done[0]}/{len(folders)}] {submission_line(name, exercises, results[name])}")

    for folder in folders:
        if folder.name not in code and result_key(folder.name) not in previous:
            finished(folder.name)
    _run_pool(code, exercises, results, root=root, workers=workers, timeout=timeout,
              time_limit=time_limit, sandbox=sandbox, finished=finished, run_as=run_as)
    snapshots.cleanup()
    return ClassResults(exercises, results, time.monotonic() - start)


def _take_in(folders: list[Path], exercises: list[Exercise],
             previous: dict[str, dict[str, ExerciseResult]],
             results: dict[str, dict[str, ExerciseResult]], snapshots: Path
             ) -> dict[str, list[tuple[str, str, int, str]]]:
    """Read every folder (intake.py): the verdicts known without running code go into
    `results` (with a resumed run's earlier ones); the code files to grade are returned."""
    code: dict[str, list[tuple[str, str, int, str]]] = {}
    for folder in folders:
        if result_key(folder.name) in previous:
            results[folder.name] = previous[result_key(folder.name)]
            continue
        found = results.setdefault(folder.name, {})
        for exercise in exercises:
            try:
                job = intake(folder, exercise, snapshots)
            except Exception as err:  # a submission shaped in a way nobody foresaw: its verdict
                job = no_score(exercise, f"reading this submission broke ({type(err).__name__}:"
                                   f" {escaped(str(err))}); graded 0, review it by hand")
            if isinstance(job, ExerciseResult):
                found[exercise.id] = job
            else:
                code.setdefault(folder.name, []).append(job)
    return code


def class_exercises(root: Path) -> list[Exercise]:
    """The harness's exercises, or the BatchError saying why there are none to grade with."""
    try:
        exercises = find_exercises(root)
    except MetadataError as err:
        raise BatchError(str(err)) from None
    if not exercises:
        raise BatchError(f"no exercises found under {root / 'exercises'}")
    return exercises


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
    pools = _Pools(code, exercises, results, root=root, timeout=timeout,
                   time_limit=time_limit, sandbox=sandbox, finished=finished, run_as=run_as)
    try:
        for name in pools.run(list(code), workers, alone=False):
            pools.run([name], 1, alone=True)
    finally:
        _stop_forkserver()


class _Pools:
    """The worker pools of one class's grading (_run_pool): the results land in `results`."""

    def __init__(self, code: dict[str, list[tuple[str, str, int, str]]],
                 exercises: list[Exercise], results: dict[str, dict[str, ExerciseResult]], *,
                 root: Path, timeout: float, time_limit: float | None, sandbox: bool,
                 finished: Callable[[str], None], run_as: tuple[int, int] | None):
        self.code, self.results, self.finished = code, results, finished
        self.task = (str(root), sandbox, timeout, time_limit, run_as)
        self.by_id = {e.id: e for e in exercises}
        self.context = multiprocessing.get_context("forkserver")
        # The workers fork from a server that has imported torch and the graders once,
        # instead of each importing them again (~2 s of CPU a worker). Nothing of a
        # submission is loaded there: the server starts before any grading.
        self.context.set_forkserver_preload(["torch", "graders.grading"])

    def run(self, names: list[str], size: int, alone: bool) -> list[str]:
        """Grade `names` in a pool of `size`; the names to grade again alone."""
        pool = concurrent.futures.ProcessPoolExecutor(size, mp_context=self.context,
                                                      initializer=_worker_start,
                                                      initargs=(os.getpid(),))
        try:
            again = self._graded_in(pool, names, size, alone)
        except BaseException:  # an interrupt: no worker (nor its evaluator) outlives it
            _stop_workers(pool)
            raise
        pool.shutdown()
        return again

    def _graded_in(self, pool: concurrent.futures.ProcessPoolExecutor, names: list[str],
                   size: int, alone: bool) -> list[str]:
        again = []
        futures = {pool.submit(grade_code, name, self.code[name], *self.task): name
                   for name in names}
        for future in concurrent.futures.as_completed(futures):
            name = futures[future]
            graded = self._collected(future, name, alone)
            if graded is None:
                again.append(name)
                continue
            for (ex_id, *_), result in zip(self.code[name], graded, strict=True):
                self.results[name][ex_id] = result
                if alone:
                    result.extra_data["graded_alone"] = True
            if not alone and size > 1 and len(names) > 1 and \
                    any(r.extra_data.get("timed_out") for r in graded):
                again.append(name)
                continue
            self.finished(name)
        return again

    def _collected(self, future: concurrent.futures.Future, name: str, alone: bool
                   ) -> list[ExerciseResult] | None:
        """A submission's results from its task; None: its worker died beside others, to be
        graded again alone."""
        try:
            return [ExerciseResult.from_dict(d) for d in future.result()]
        except concurrent.futures.process.BrokenProcessPool:
            if not alone:
                return None
            why = ("the grading worker for this submission died, also when it was graded "
                   "alone; graded 0, review it by hand")
        except Exception as err:  # the grader itself broke: an error verdict
            why = f"grading broke ({type(err).__name__}: {err}); graded 0, review it by hand"
        return [no_score(self.by_id[ex_id], why) for ex_id, *_ in self.code[name]]


def _stop_forkserver() -> None:
    """End the forkserver once its workers are gone. Left to itself it ends only after this
    process has, and takes seconds to (it unloads torch): a grade-dir that was gone would
    seem to have left it behind. It holds nothing but its imports, so it is killed; a later
    pool of this process starts a new one."""
    import multiprocessing.forkserver
    server = getattr(multiprocessing.forkserver, "_forkserver", None)
    pid = getattr(server, "_forkserver_pid", None)
    if pid is None:
        return
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(Exception):  # its own bookkeeping: reaps it, closes its pipe
        server._stop()


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Stop a pool now: nothing more is started, each worker gets SIGTERM (it stops its
    evaluator child and ends, _worker_stop), and one still there after the grace is killed.
    concurrent.futures has no public way to reach its processes before Python 3.14."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.terminate()
    deadline = time.monotonic() + WORKER_GRACE_S
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join(5.0)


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
    return f"{escaped(result_key(name))}: {score:g}/{total:g} — " + ", ".join(parts)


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
            # records whose claimed outcome the grader's own run did not reproduce
            row["claimed_runs_disagree"] = sum(
                r.extra_data.get("claimed_run_disagrees") is True for r in graded)
        rows.append({c: row.get(c, "") for c in CSV_COLUMNS})
    return rows


def write_csv_atomic(path: Path, rows: list[dict],
                     columns: tuple[str, ...] = CSV_COLUMNS) -> None:
    write_text_atomic(path, gradebook.csv_text(rows, columns, end="\n"))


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
            if row["claimed_runs_disagree"]:
                line += (f"; claimed run disagrees {row['claimed_runs_disagree']} (the "
                         "gradebook's review column names them)")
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


def _beside_json(json_path: str | None, suffix: str, ext: str = ".csv") -> Path:
    """NAME-<suffix><ext> beside --json NAME.json, else grade-dir-<suffix><ext> here."""
    if json_path:
        return Path(json_path).with_name(f"{Path(json_path).stem}-{suffix}{ext}")
    return Path(f"grade-dir-{suffix}{ext}")


def output_files(json_path: str | None, csv_path: str | None, gradebook_path: str | None,
                 journal_path: str | None, lms: str | None, lms_path: str | None
                 ) -> tuple[Path, Path, Path, Path | None, list[Path]]:
    """Where a class's files go (summary, gradebook, journal, LMS gradebook: beside --json
    unless named), and all of them; BatchError when two are the same file."""
    csv_target = Path(csv_path) if csv_path else _beside_json(json_path, "summary")
    book_target = Path(gradebook_path) if gradebook_path else _beside_json(json_path,
                                                                            "gradebook")
    journal_target = Path(journal_path) if journal_path else _beside_json(json_path, "journal",
                                                                          ".jsonl")
    lms_target = (Path(lms_path) if lms_path else _beside_json(json_path, lms)) if lms else None
    targets = ([Path(json_path)] if json_path else []) + [csv_target, book_target,
                                                           journal_target] + \
        ([lms_target] if lms_target else [])
    if len({t.resolve() for t in targets}) < len(targets):
        raise BatchError("--json, --csv, --gradebook, --journal and --lms-csv must be "
                         "different files")
    return csv_target, book_target, journal_target, lms_target, targets


@keeps_the_key   # it grades with the course's key, and puts the variable back when it returns
def grade_dir_command(directory: Path, *, root: Path = ROOT, json_path: str | None = None,
                      csv_path: str | None = None, workers: int | None = None,
                      timeout: float | None = None, time_limit: float | None = None,
                      no_sandbox: bool = False, say: Say = print,
                      gradebook_path: str | None = None, journal_path: str | None = None,
                      resume: bool = False, roster_path: str | None = None,
                      lms: str | None = None, lms_path: str | None = None,
                      only: list[str] | None = None, shard: str | None = None) -> int:
    """The CLI command: grade, journal each submission as it is graded, then write the JSON
    and the CSVs from the journal and print the summary. Exit 0 when every item of every
    submission is complete, 1 otherwise; 2 on bad usage (BatchError) and when stopped by
    Ctrl-C, SIGTERM or SIGHUP (what was graded is written all the same). `resume`: take the
    journal's results and grade only the submissions it lacks. `roster_path`: the roster
    (roster.py) the folders are matched to; `lms` ("canvas"): also write that LMS's gradebook
    (at `lms_path`). `only`: regrade these folders of a class graded before and rewrite its
    files; `shard` ("K/N"): grade that share of the class (shards.py)."""
    csv_target, book_target, journal_target, lms_target, targets = output_files(
        json_path, csv_path, gradebook_path, journal_path, lms, lms_path)
    for problem in filter(None, map(_writable, targets)):
        raise BatchError(problem)
    # a wrong argument is said before a missing sandbox
    folders, _, timeout = _arguments(directory, workers, timeout)
    plan = _plan(folders, roster_path=roster_path, lms=lms, lms_path=lms_path, only=only,
                 shard=shard, resume=resume, json_path=json_path)
    _sandbox_or_refuse(no_sandbox)
    exercises = class_exercises(root)
    header = _course_header(root, exercises, directory, plan, sandbox=not no_sandbox,
                            timeout=timeout, time_limit=time_limit)
    if only:
        book, previous = _open_for_only(journal_target, header, exercises, plan.only, say)
    else:
        book, previous = _open_journal(journal_target, header, exercises, resume, say)
    if no_sandbox:
        say("WARNING: --no-sandbox: submissions run unconfined, as this user")
    start = time.monotonic()
    stopped = ""
    with _stop_signals() as signals:
        try:
            grade_class(directory, root=root, workers=workers, timeout=timeout,
                        time_limit=time_limit, sandbox=not no_sandbox, say=say,
                        previous=previous, chosen=plan.chosen,
                        on_graded=lambda name, found: book.append(
                            result_key(name), [found[e.id].to_dict() for e in exercises]))
            book.finish()
        except KeyboardInterrupt:
            stopped = signals.received or "Ctrl-C"
        finally:
            signals.armed = False
            book.close()
            # the files are built from the journal alone, whatever happened above
            results, rows = _write_class_files(
                plan, folders, exercises, header, stopped, time.monotonic() - start,
                journal_target=journal_target, json_path=json_path, csv_target=csv_target,
                book_target=book_target, lms_target=lms_target)
    files = "; ".join([f"summary: {csv_target}", f"gradebook: {book_target}",
                       *([f"{lms} gradebook: {lms_target}"] if lms_target else []),
                       *([f"Gradescope results: {json_path}"] if json_path else []),
                       f"journal: {journal_target}"])
    return _say_outcome(say, plan, results, rows, len(folders), stopped, no_sandbox,
                        journal_target, files)


def _say_outcome(say: Say, plan: _Plan, results: ClassResults, rows: list[dict], total: int,
                 stopped: str, no_sandbox: bool, journal_target: Path, files: str) -> int:
    """The summary grade-dir prints at the end, and its exit status."""
    say("")
    say(summary_text(rows))
    for line in plan.check.lines() if plan.check else []:
        say(line)
    if no_sandbox:
        say("Graded WITHOUT a sandbox (--no-sandbox).")
    records = journal.read(journal_target).records
    graded = sum(result_key(f.name) in records for f in plan.written)
    say(_what_was_graded(plan, graded, total, results.seconds))
    say(files)
    if stopped:
        say(f"Stopped by {stopped}: the {len(plan.written) - graded} submission(s) not graded "
            "are marked so in the results; the same command with --resume grades only those.")
        return 2
    return 0 if results.complete() else 1


def _sandbox_or_refuse(no_sandbox: bool) -> None:
    missing = sandbox_unavailable()
    if missing and not no_sandbox:
        raise BatchError(f"grade-dir runs every submission in a sandbox, and {missing}; "
                         "or pass --no-sandbox to grade without one (said in every result)")


def _course_header(root: Path, exercises: list[Exercise], directory: Path, plan: _Plan, *,
                   sandbox: bool, timeout: float, time_limit: float | None) -> dict:
    """The journal's header: what makes two runs the same grading. The examples are drawn
    from the course's key (set here), which learners' checkouts do not hold; a journal written
    under another key is another grading."""
    use_course_key(root)
    return journal.course(root, exercises, Path(directory).resolve(), {
        "profile": os.environ.get("HYPOTHESIS_PROFILE", "learner"), "sandbox": sandbox,
        "timeout": timeout, "time_limit": time_limit,
        "key": hashlib.sha256(grading_key().encode("utf-8")).hexdigest()[:16],
        **({"shard": shard_text(plan.shard)} if plan.shard else {})})


def _write_class_files(plan: _Plan, folders: list[Path], exercises: list[Exercise],
                       header: dict, stopped: str, seconds: float, *, journal_target: Path,
                       json_path: str | None, csv_target: Path, book_target: Path,
                       lms_target: Path | None) -> tuple[ClassResults, list[dict]]:
    """The class's files, built from the journal alone: (the results, the summary's rows)."""
    results = from_journal(journal_target, plan.written, exercises, stopped, seconds)
    rows = summary_rows(results)
    entry = None
    if plan.shard:
        # what the journal holds (a stopped run's "not graded" placeholders are no results:
        # merge refuses the shard until --resume has graded them)
        done = journal.read(journal_target).records
        entry = shard_entry(*plan.shard, [result_key(f.name) for f in folders], header,
                            {result_key(f.name): done[result_key(f.name)]
                             for f in plan.written if result_key(f.name) in done})
    try:
        gradebook.write_class_files(
            results, json_path=Path(json_path) if json_path else None, summary_path=csv_target,
            gradebook_path=book_target, summary_rows=rows, summary_columns=CSV_COLUMNS,
            check=plan.check, canvas_path=lms_target, shard=entry)
    except OSError as err:
        raise BatchError(f"cannot write the results: {err}") from None
    return results, rows


def _what_was_graded(plan: _Plan, graded: int, total: int, seconds: float) -> str:
    """The summary's line saying how much of the class this run graded."""
    if plan.only:
        return (f"\nRegraded {len(plan.only)} submission(s) ("
                + ", ".join(escaped(k) for k in sorted(plan.only)) + "); the class's files now "
                f"hold {graded} of {len(plan.written)} submission(s) graded")
    if plan.shard:
        return (f"\nShard {shard_text(plan.shard)}: {len(plan.written)} of the class's "
                f"{total} submission folder(s); graded {graded} in {seconds:.1f} s; join the "
                "shards' JSON files with python -m graders merge")
    return f"\nGraded {graded} of {total} submission(s) in {seconds:.1f} s"


@dataclasses.dataclass
class _Plan:
    """What one grade-dir run grades and writes, from its options."""
    written: list[Path]                    # the folders the files hold, in class order
    chosen: Callable[[str], bool] | None   # the folders graded now (None: all of them)
    check: RosterCheck | None = None
    shard: tuple[int, int] | None = None
    only: set[str] = dataclasses.field(default_factory=set)   # --only's results keys


def _plan(folders: list[Path], *, roster_path: str | None, lms: str | None,
          lms_path: str | None, only: list[str] | None, shard: str | None, resume: bool,
          json_path: str | None) -> _Plan:
    """The run's roster, shard and --only folders, or the BatchError saying which option is
    wrong (before anything is graded)."""
    keys = [result_key(f.name) for f in folders]
    check = None
    if roster_path:
        try:
            check = check_roster(read_roster(Path(roster_path)), keys)
        except RosterError as err:
            raise BatchError(str(err)) from None
    if lms and check is None:
        raise BatchError(f"--lms {lms} needs --roster FILE: the LMS matches learners by the "
                         "SIS ids the roster gives each folder")
    if lms_path and not lms:
        raise BatchError("--lms-csv needs --lms canvas")
    if only and (resume or shard):
        raise BatchError("--only regrades named folders of a graded class; it does not go "
                         "with " + ("--resume" if resume else "--shard"))
    if shard:
        if not json_path:
            raise BatchError("--shard needs --json PATH: merge joins the shards' JSON files")
        try:
            index, count = parse_shard(shard)
        except ShardError as err:
            raise BatchError(str(err)) from None
        mine = [f for f, k in zip(folders, keys, strict=True) if shard_of(k, count) == index]
        return _Plan(mine, lambda name: shard_of(result_key(name), count) == index, check,
                     (index, count))
    if only:
        by_name = {f.name: result_key(f.name) for f in folders}
        by_name.update({k: k for k in keys})   # a key as the JSON writes it names it too
        unknown = [n for n in only if n.rstrip("/") not in by_name]
        if unknown:
            shown = ", ".join(repr(escaped(n)) for n in unknown)
            raise BatchError(f"--only: {shown} is not a submission folder of "
                             f"{folders[0].parent if folders else 'the class'}; nothing was "
                             "graded (the names are the folders' names)")
        recorded = gradebook.recorded_roster(Path(json_path)) if json_path else None
        if recorded is not None and not roster_path:
            raise BatchError(f"--only: {json_path} was made with --roster {escaped(recorded)}; "
                             "give --roster (and --lms) again, or the class's roster entry and "
                             "LMS gradebook would be dropped or left stale")
        wanted = {by_name[n.rstrip("/")] for n in only}
        return _Plan(folders, lambda name: result_key(name) in wanted, check, only=wanted)
    return _Plan(folders, None, check)


def shard_text(shard: tuple[int, int]) -> str:
    return f"{shard[0]}/{shard[1]}"


def _open_for_only(path: Path, header: dict, exercises: list[Exercise], keys: set[str],
                   say: Say) -> tuple[journal.Journal, dict[str, dict[str, ExerciseResult]]]:
    """The class's journal, opened to add the regraded submissions, and every result it holds
    but those of `keys`. Refused when there is none, or when it was written for other harness
    code, exercises or settings (the class folder may have moved)."""
    if not path.exists():
        raise BatchError(f"--only regrades submissions of a class graded before, and there is "
                         f"no journal at {path}: give the --json (or --journal) of that run, "
                         "or grade the whole class first")
    try:
        state = journal.read(path)
        found = state.header.get("course") or {}
        mine = {k: v for k, v in header.items() if k != "directory"}
        theirs = {k: v for k, v in found.items() if k != "directory"}
        if mine != theirs:
            raise BatchError(f"--only: {path} was written by a run that differs in "
                             f"{journal._differences(theirs, mine)}; regrading some learners "
                             "now would mix two gradings: grade the whole class again")
        book, state = journal.Journal.resume(path, found)
    except journal.JournalError as err:
        raise BatchError(str(err)) from None
    try:
        previous = {key: _record(records, exercises) for key, records in state.records.items()
                    if key not in keys}
    except (TypeError, ValueError, KeyError) as err:
        book.close()
        raise BatchError(f"{path}: a record cannot be read ({type(err).__name__}: {err}); "
                         "grade the whole class again") from None
    return book, previous


def _open_journal(path: Path, header: dict, exercises: list[Exercise], resume: bool,
                  say: Say) -> tuple[journal.Journal, dict[str, dict[str, ExerciseResult]]]:
    """The run's journal, and (resuming) the results it already holds, by result key."""
    try:
        if not resume or not path.exists():
            if resume:
                say(f"--resume: there is no journal at {path} yet; grading every submission")
            return journal.Journal.start(path, header), {}
        book, state = journal.Journal.resume(path, header)
    except journal.JournalError as err:
        raise BatchError(str(err)) from None
    if state.torn:
        say(f"{path}: its last line was cut short (a run was killed while writing it); "
            "that submission is graded again")
    try:
        previous = {key: _record(records, exercises) for key, records in state.records.items()}
    except (TypeError, ValueError, KeyError) as err:
        book.close()
        raise BatchError(f"{path}: a record cannot be read ({type(err).__name__}: {err}); "
                         "delete the journal to grade everything again") from None
    return book, previous


def _record(records: list[dict], exercises: list[Exercise]) -> dict[str, ExerciseResult]:
    found = {r.exercise: r for r in map(ExerciseResult.from_dict, records)}
    for exercise in exercises:
        if exercise.id not in found:
            raise KeyError(f"no result for {exercise.id}")
    return {e.id: found[e.id] for e in exercises}


def from_journal(path: Path, folders: list[Path], exercises: list[Exercise], stopped: str = "",
                 seconds: float = 0.0) -> ClassResults:
    """The class's results as the journal at `path` holds them, one per folder in folder
    order (so a resumed run's files equal an uninterrupted run's); a folder it lacks gets an
    error verdict saying it was not graded."""
    records = journal.read(path).records
    by_submission = {}
    for folder in folders:
        key = result_key(folder.name)
        if key in records:
            by_submission[folder.name] = _record(records[key], exercises)
            continue
        why = f"grading was stopped by {stopped}" if stopped else "grading was stopped"
        by_submission[folder.name] = {e.id: no_score(e, f"Not graded: {why} before this "
                                                       "submission was; grade-dir --resume "
                                                       "grades it") for e in exercises}
    return ClassResults(exercises, by_submission, seconds)


class _Signals:
    received = ""     # the stop signal that arrived first, as the summary names it
    armed = True      # False once the results are being written: nothing may cut that short


@contextlib.contextmanager
def _stop_signals() -> Iterator[_Signals]:
    """SIGTERM and SIGHUP handled as Ctrl-C is (a KeyboardInterrupt in the grading, so the
    workers are stopped and what was graded is written); the first one only: later ones, and
    any while the results are written, are ignored."""
    signals = _Signals()

    def stop(signum: int, frame: Any) -> None:
        if signals.armed and not signals.received:
            signals.received = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else \
                signal.Signals(signum).name
            raise KeyboardInterrupt(signals.received)

    old = {s: signal.signal(s, stop) for s in journal.STOP_SIGNALS}
    try:
        yield signals
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
