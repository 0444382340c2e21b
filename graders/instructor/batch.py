"""Batch grading of a class, for `python -m graders grade-dir DIR ...` (grade_dir.py: its
options, journal and files) and the Gradescope runner (autograder_run.py, one submission). The
class's files are written by gradebook.py with summary.py's table, the roster read by
roster.py, a shard's share chosen by shards.py (merge.py joins the shards).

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

import concurrent.futures
import contextlib
import dataclasses
import multiprocessing
import os
import re
import select
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.evaluator.process import Limits
from graders.evaluator.text import escaped
from graders.instructor.intake import intake, is_submission
from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.results import (
    ExerciseResult,
    gradescope_results,
    no_score,
    result_key,
)

DEFAULT_TIMEOUT_S = 30.0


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
    # --time-limit reaches each call through grade_files (run_suite's call_limit), the one
    # place a call's limit is chosen: the caller's, else the exercise's, else Limits.call_s
    limits = Limits(exercise_s=timeout, run_as=None if sandbox else run_as)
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
    folders, workers, timeout = class_arguments(directory, workers, timeout, single=single)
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


def class_arguments(directory: Path, workers: int | None, timeout: float | None, *,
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

