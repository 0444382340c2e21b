"""Batch grading of a class: `python -m graders grade-dir DIR [--json PATH] [--csv PATH]
[--workers N] [--timeout S]`.

Every sub-folder of DIR is one learner's submission. It may hold the code exercise files
(`ex3_bughunt_forward_noise.py`, ...: at its top, under `exercises/{promoted,suggested}/`, or
once anywhere a few folders down) and the learner state `.z2r/predictions/EX.json` of the
predict-then-run exercises (with `outputs/exercises/` when the learner kept the runs, to check
the recorded metrics hashes). The harness's own exercise metadata and graders decide: the
submission's files are only ever the implementation or the record being graded.

Isolation. This process imports torch and the graders once, single-threaded, then forks one
child per exercise of each submission (a fresh interpreter per job would pay ~2 s of imports
every time). Each child: its own session (killed as a group at the time limit), stdin closed,
output to a bounded file, no core dumps, a cap on file size and address space, its own empty
scratch folder as working directory holding a copy of the one file it grades. Network: when
this runs as root the child enters a new network namespace first (no interface but a loopback
that is down: nothing leaves the machine, native code included); in every case an audit hook
refuses sockets, new processes and ctypes from Python code. What this does not stop: code that
reads other files it can name, or that tampers with the grader objects in its own process (the
parent re-checks the shape and the points of what comes back, not its honesty).

ex1/ex2 are graded from the learner's record alone (`graders.predict.recorded_result`), never
by re-running the toy; a corrupt, hand-edited or missing record is a per-submission verdict.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import dataclasses
import io
import json
import os
import re
import resource
import shutil
import signal
import stat
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.results import (
    COMPLETE_STATES,
    ExerciseResult,
    TestResult,
    gradescope_results,
    write_json_atomic,
)

DEFAULT_TIMEOUT_S = 30.0
FILE_LIMIT = 1_000_000        # bytes: a submitted exercise file or prediction record
METRICS_LIMIT = 5_000_000     # bytes: one metrics.json kept for the hash comparison
OUTPUT_LIMIT = 64 << 20       # bytes a child may write to any file (RLIMIT_FSIZE)
MEMORY_HEADROOM = 4 << 30     # bytes of address space a child may add to what it inherits
SEARCH_DEPTH = 4              # folders below a submission searched for a misplaced file
STDERR_TAIL = 1500
CLONE_NEWNET = 0x40000000
BLOCKED_EVENTS = ("socket.", "subprocess.", "os.system", "os.exec", "os.posix_spawn",
                  "os.spawn", "os.fork", "os.forkpty", "pty.", "ctypes.", "urllib.",
                  "http.client.", "ftplib.", "smtplib.", "webbrowser.", "ssl.")
CSV_COLUMNS = ("exercise", "kind", "title", "submissions", "complete", "complete_rate",
               "not_attempted", "failing", "passing", "predicted", "checked", "error",
               "timed_out", "mean_score", "max_score", "check_pass_rates",
               "top_misconceptions", "predictions", "predictions_checked",
               "predictions_right", "first_predictions_right")

Say = Callable[[str], None]


class BatchError(Exception):
    """Bad usage or an environment that cannot grade (exit 2)."""


# ---- finding what a submission holds ---------------------------------------------------------
def submissions(directory: Path) -> list[Path]:
    """The submission folders of DIR (hidden ones skipped), in name order."""
    if not directory.is_dir():
        raise BatchError(f"{directory}: not a folder (grade-dir takes a folder holding one "
                         "sub-folder per submission)")
    found = sorted((p for p in directory.iterdir() if not p.name.startswith(".")
                    and p.is_dir() and not p.is_symlink()), key=lambda p: _natural(p.name))
    if not found:
        raise BatchError(f"{directory} has no submission folders (one sub-folder per learner)")
    return found


def _natural(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _regular(path: Path, limit: int) -> str:
    """'' when `path` is a regular file of at most `limit` bytes, else why not."""
    try:
        info = os.lstat(path)
    except OSError as err:
        return f"cannot be read ({err.strerror})"
    if stat.S_ISLNK(info.st_mode):
        return "is a symbolic link; submit the file itself"
    if not stat.S_ISREG(info.st_mode):
        return "is not a regular file"
    if info.st_size > limit:
        return f"is {info.st_size:,} bytes (more than {limit:,}); that is not an exercise file"
    return ""


def _walk(base: Path, depth: int) -> list[Path]:
    """Every path below `base`, `depth` folders deep at most, never following symlinks."""
    out = []
    for top, dirs, files in os.walk(base, followlinks=False):
        level = len(Path(top).relative_to(base).parts)
        dirs[:] = [] if level >= depth else [d for d in dirs if not d.startswith(".")]
        out += [Path(top) / f for f in files]
    return out


def locate_file(sub: Path, exercise: Exercise) -> tuple[Path | None, str]:
    """(the submitted file of a code exercise or None, the problem when there is one)."""
    name = exercise.path.name
    for candidate in (sub / name, sub / "exercises" / "promoted" / name,
                      sub / "exercises" / "suggested" / name):
        if os.path.lexists(candidate):
            problem = _regular(candidate, FILE_LIMIT)
            return (None, f"{candidate.relative_to(sub)} {problem}") if problem \
                else (candidate, "")
    found = [p for p in _walk(sub, SEARCH_DEPTH) if p.name == name]
    if len(found) > 1:
        listed = ", ".join(str(p.relative_to(sub)) for p in found[:5])
        return None, f"{name} is there {len(found)} times ({listed}); submit one"
    if found:
        problem = _regular(found[0], FILE_LIMIT)
        return (None, f"{found[0].relative_to(sub)} {problem}") if problem else (found[0], "")
    return None, ""


# ---- one job, in the child --------------------------------------------------------------------
@dataclasses.dataclass
class Job:
    submission: str
    sub_dir: Path
    exercise: Exercise
    source: Path | None      # code: the submitted file; predict: unused (the child copies)

    @property
    def key(self) -> tuple[str, str]:
        return self.submission, self.exercise.id


def _audit(event: str, args: tuple) -> None:
    if event.startswith(BLOCKED_EVENTS):
        raise PermissionError(f"{event} is disabled while grading (no network, no new "
                              "processes, no ctypes)")


def _copy_regular(src: Path, dest: Path, limit: int) -> str:
    """Copy a regular file without following a symlink or blocking on a FIFO; '' or why not."""
    try:
        fd = os.open(src, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as err:
        return f"cannot be read ({err.strerror})"
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(f.fileno())
        if not stat.S_ISREG(info.st_mode):
            return "is not a regular file"
        if info.st_size > limit:
            return f"is larger than {limit:,} bytes"
        data = f.read(limit + 1)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_bytes(data)
    return ""


def _copy_predict_inputs(job: Job, tmp: Path) -> tuple[Path, Path | None, str]:
    """The record (and the kept metrics) into the scratch folder: (state root, outputs root
    or None, a problem with the record)."""
    ex_id = job.exercise.id
    state_root = tmp / ".z2r"
    record = job.sub_dir / ".z2r" / "predictions" / f"{ex_id}.json"
    problem = ""
    if os.path.lexists(record):
        problem = _copy_regular(record, state_root / "predictions" / f"{ex_id}.json",
                                FILE_LIMIT)
        problem = f".z2r/predictions/{ex_id}.json {problem}" if problem else ""
    runs = job.sub_dir / "outputs" / "exercises" / ex_id
    outputs = None
    if runs.is_dir() and not runs.is_symlink():
        outputs = tmp / "outputs"
        for run in sorted(p for p in runs.iterdir() if p.is_dir() and not p.is_symlink()):
            _copy_regular(run / "metrics.json", outputs / ex_id / run.name / "metrics.json",
                          METRICS_LIMIT)
    return state_root, outputs, problem


def _child(job: Job, tmp: Path, out: Path, class_dir: Path, time_limit: float | None,
           libc: Any) -> None:
    """Runs in the forked child: confine, grade, write the result, _exit. Never returns."""
    code = 70
    try:
        os.setsid()
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        log = os.open(tmp / "output.txt", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(log, 1)
        os.dup2(log, 2)
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        resource.setrlimit(resource.RLIMIT_FSIZE, (OUTPUT_LIMIT, OUTPUT_LIMIT))
        with contextlib.suppress(OSError, ValueError):
            size = _address_space()
            if size:
                resource.setrlimit(resource.RLIMIT_AS, (size + MEMORY_HEADROOM,) * 2)
        namespace = libc is not None and libc.unshare(CLONE_NEWNET) == 0
        sys.path[:] = [p for p in sys.path if not _inside(p, class_dir)]
        os.chdir(tmp)
        work = tmp / "work"
        work.mkdir()
        if job.exercise.kind == "predict":
            state_root, outputs, problem = _copy_predict_inputs(job, work)
            sys.addaudithook(_audit)
            result = _grade_record(job, state_root, outputs, problem)
        else:
            local = work / job.exercise.path.name
            problem = _copy_regular(job.source, local, FILE_LIMIT)
            os.chdir(work)
            sys.addaudithook(_audit)  # from here on, the learner's code may run
            import torch
            torch.set_num_threads(1)
            if problem:
                result = failed_result(job.exercise, f"{job.source.name} {problem}")
            else:
                from graders.grading import grade
                result = grade(job.exercise, Path(local.name), time_limit=time_limit)
        result = _relabel(result, str(work), job.submission)
        result.extra_data["network"] = "namespace+audit" if namespace else "audit"
        write_json_atomic(out, result.to_dict())
        code = 0
    except BaseException:  # the grader itself broke: say so on the child's stderr
        with contextlib.suppress(BaseException):
            os.write(2, traceback.format_exc().encode())
    finally:
        os._exit(code)


def _address_space() -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _inside(path: str, folder: Path) -> bool:
    try:
        return Path(path or ".").resolve().is_relative_to(folder)
    except (OSError, ValueError):
        return False


def _grade_record(job: Job, state_root: Path, outputs: Path | None,
                  problem: str) -> ExerciseResult:
    if problem:
        return failed_result(job.exercise, problem, state="error")
    from graders.predict import recorded_result
    try:
        return recorded_result(job.exercise, state_root=state_root, outputs_root=outputs)
    except Exception as err:  # a record shaped in a way nobody foresaw: a verdict, not a crash
        return failed_result(job.exercise, f"the prediction record could not be read "
                             f"({type(err).__name__}: {err})", state="error")


def _relabel(result: ExerciseResult, scratch: str, submission: str) -> ExerciseResult:
    """Scratch paths in the texts become the submission's name (what an instructor knows)."""
    def fix(text: str) -> str:
        text = text.replace(scratch + os.sep, f"{submission}/").replace(scratch, submission)
        # A broken record's backup copy was made in the scratch folder, not the submission.
        return "\n".join(line for line in text.split("\n")
                         if not line.startswith("It was left as it is, and a copy was saved"))
    result.message = fix(result.message)
    result.next_step = fix(result.next_step)
    for test in result.tests:
        test.output = fix(test.output)
    return result


# ---- results made here -----------------------------------------------------------------------
def failed_result(exercise: Exercise, message: str, state: str = "failing",
                  **extra: Any) -> ExerciseResult:
    """A result worth nothing, with the exercise's full points as its maximum."""
    test = TestResult(f"{exercise.id}: {exercise.title}", 0.0, exercise.points, "failed",
                      message)
    return ExerciseResult(exercise.id, state, [test], {"kind": exercise.kind, **extra}, message,
                          exercise.title, exercise.kind, exercise.points)


def not_submitted(exercise: Exercise) -> ExerciseResult:
    names = f"{exercise.path.name} (or exercises/*/{exercise.path.name})"
    return failed_result(exercise, f"Not attempted: the submission holds no {names}.",
                         state="not_attempted", submitted=False)


def _checked_result(job: Job, raw: dict) -> ExerciseResult:
    """The child's result, with its shape and points checked against the harness's metadata."""
    ex = job.exercise
    try:
        result = ExerciseResult.from_dict(raw)
    except (TypeError, ValueError, KeyError) as err:
        return failed_result(ex, f"the grading process returned an unreadable result ({err}); "
                             "graded 0, review this submission by hand", state="error")
    bad = []
    if result.exercise != ex.id:
        bad.append(f"it is about {result.exercise!r}")
    if any(not 0 <= t.score <= t.max_score for t in result.tests):
        bad.append("a test scored outside 0..its maximum")
    if abs(result.max_score - ex.points) > 1e-9 or result.score > ex.points + 1e-9:
        bad.append(f"{result.score:g}/{result.max_score:g} points, the exercise has "
                   f"{ex.points:g}")
    if bad:
        return failed_result(ex, "the grading process returned an inconsistent result ("
                             + "; ".join(bad) + "); graded 0, review this submission by hand",
                             state="error")
    return result


def _died(job: Job, status: int, tail: str) -> ExerciseResult:
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        how = f"was killed by signal {number} ({signal.Signals(number).name})" \
            if number in signal.valid_signals() else f"was killed by signal {number}"
    else:
        how = f"ended with exit code {os.WEXITSTATUS(status)}"
    if "did not return within" in tail and "grading stopped" in tail:
        lead = "the submission ignored the time limit"
    else:
        lead = "the submission may call os._exit or crash the interpreter"
    return failed_result(job.exercise, f"the grading process {how} before writing a result: "
                         f"{lead}." + (f"\nLast output:\n{tail}" if tail else ""),
                         crashed=True)


# ---- the parent ------------------------------------------------------------------------------
def _thread_count() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 1


def prepare_parent() -> None:
    """Before torch is imported: one thread per process (workers run side by side, and a
    process with helper threads cannot be forked safely)."""
    if "torch" not in sys.modules:
        for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ[name] = "1"
    os.environ.setdefault("HYPOTHESIS_PROFILE", "ci")  # every learner gets the same examples


def _load_graders(exercises: list[Exercise]) -> None:
    """Import everything a child needs, and grade each solution once, so that every forked
    child starts warm."""
    import torch
    torch.set_num_threads(1)
    import graders.predict  # noqa: F401  (imported here, inherited by every child)
    from graders.grading import grade, suite_for
    for exercise in exercises:
        if exercise.kind == "predict":
            continue
        suite_for(exercise)
        solution = ROOT / "graders" / "variants" / exercise.id / "solution.py"
        if solution.is_file():
            with contextlib.redirect_stdout(io.StringIO()):
                grade(exercise, solution)


def _libc() -> Any:
    if os.geteuid() != 0:
        return None
    try:
        import ctypes
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


@dataclasses.dataclass
class Running:
    job: Job
    pid: int
    tmp: Path
    deadline: float
    started: float


def run_jobs(jobs: list[Job], class_dir: Path, *, workers: int, timeout: float,
             time_limit: float | None,
             on_result: Callable[[Job, ExerciseResult], None]) -> None:
    """Fork one child per job, at most `workers` at a time, each stopped at `timeout`."""
    if _thread_count() > 1:
        raise BatchError("grade-dir forks one process per job and must start single-threaded "
                         f"(this process has {_thread_count()} threads): run it as "
                         "`python -m graders grade-dir`")
    libc = _libc()
    pending = collections.deque(jobs)
    running: dict[int, Running] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                job = pending.popleft()
                tmp = Path(tempfile.mkdtemp(prefix="z2r-batch-"))
                sys.stdout.flush()
                sys.stderr.flush()
                pid = os.fork()
                if pid == 0:
                    _child(job, tmp, tmp / "result.json", class_dir, time_limit, libc)
                now = time.monotonic()
                running[pid] = Running(job, pid, tmp, now + timeout, now)
            ended = False
            for run in list(running.values()):  # our own children only, never waitpid(-1)
                pid, status = os.waitpid(run.pid, os.WNOHANG)
                if pid:
                    result = _collect(run, status)
                elif time.monotonic() > run.deadline:
                    _kill(run.pid)
                    os.waitpid(run.pid, 0)
                    result = failed_result(
                        run.job.exercise, f"grading did not finish within {timeout:g} s (the "
                        "submission hangs, perhaps in native code, or ignores the per-call "
                        "time limit); it was stopped", timed_out=True,
                        batch_seconds=round(time.monotonic() - run.started, 3))
                else:
                    continue
                _kill(run.pid)  # the group: anything the child left running
                del running[run.pid]
                shutil.rmtree(run.tmp, ignore_errors=True)
                on_result(run.job, result)
                ended = True
            if not ended:
                time.sleep(0.005)
    finally:
        for run in running.values():  # interrupted: stop every child still running
            _kill(run.pid)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(run.pid, 0)
            shutil.rmtree(run.tmp, ignore_errors=True)


def _kill(pid: int) -> None:
    for target in (lambda: os.killpg(pid, signal.SIGKILL), lambda: os.kill(pid, signal.SIGKILL)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            target()


def _collect(run: Running, status: int) -> ExerciseResult:
    out = run.tmp / "result.json"
    seconds = round(time.monotonic() - run.started, 3)
    if os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 and out.is_file():
        try:
            result = _checked_result(run.job, json.loads(out.read_text(encoding="utf-8")))
        except (OSError, ValueError) as err:
            result = failed_result(run.job.exercise, f"unreadable result ({err})", state="error")
    else:
        try:
            with open(run.tmp / "output.txt", "rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - STDERR_TAIL))
                tail = f.read().decode("utf-8", "replace").strip()
        except OSError:
            tail = ""
        result = _died(run.job, status, tail)
    result.extra_data["batch_seconds"] = seconds
    return result


# ---- the whole class -------------------------------------------------------------------------
@dataclasses.dataclass
class ClassResults:
    exercises: list[Exercise]
    by_submission: dict[str, dict[str, ExerciseResult]]
    seconds: float

    def gradescope(self) -> dict:
        return {name: gradescope_results([found[e.id] for e in self.exercises])
                for name, found in self.by_submission.items()}


def grade_class(directory: Path, *, root: Path = ROOT, workers: int | None = None,
                timeout: float | None = None, time_limit: float | None = None,
                say: Say = print) -> ClassResults:
    """Grade every submission folder of `directory` (see the module docstring)."""
    start = time.monotonic()
    directory = Path(directory).resolve()
    folders = submissions(directory)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise BatchError("--workers must be at least 1")
    timeout = DEFAULT_TIMEOUT_S if timeout is None else timeout
    if not timeout > 0:
        raise BatchError("--timeout must be a positive number of seconds")
    try:
        exercises = find_exercises(root)
    except MetadataError as err:
        raise BatchError(str(err)) from None
    if not exercises:
        raise BatchError(f"no exercises found under {root / 'exercises'}")
    prepare_parent()
    _load_graders(exercises)

    results: dict[str, dict[str, ExerciseResult]] = {f.name: {} for f in folders}
    jobs = []
    for folder in folders:
        for exercise in exercises:
            if exercise.kind == "predict":
                jobs.append(Job(folder.name, folder, exercise, None))
                continue
            path, problem = locate_file(folder, exercise)
            if problem:
                results[folder.name][exercise.id] = failed_result(exercise, problem)
            elif path is None:
                results[folder.name][exercise.id] = not_submitted(exercise)
            else:
                jobs.append(Job(folder.name, folder, exercise, path))
    for job in jobs:
        results[job.submission][job.exercise.id] = None  # type: ignore[assignment]
    done = [0]

    def finished(job: Job, result: ExerciseResult) -> None:
        found = results[job.submission]
        found[job.exercise.id] = result
        if all(found.get(e.id) is not None for e in exercises):
            done[0] += 1
            say(f"[{done[0]}/{len(folders)}] {submission_line(job.submission, exercises, found)}")

    for folder in folders:  # submissions without any job are complete already
        found = results[folder.name]
        if all(found.get(e.id) is not None for e in exercises):
            done[0] += 1
            say(f"[{done[0]}/{len(folders)}] {submission_line(folder.name, exercises, found)}")
    run_jobs(jobs, directory, workers=workers, timeout=timeout, time_limit=time_limit,
             on_result=finished)
    return ClassResults(exercises, results, time.monotonic() - start)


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
    return f"{name}: {score:g}/{total:g} — " + ", ".join(parts)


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


def write_csv_atomic(path: Path, rows: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text.getvalue(), encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def summary_text(rows: list[dict]) -> str:
    lines = []
    for row in rows:
        line = (f"{row['exercise']} ({row['kind']}): {row['complete']} of {row['submissions']} "
                f"complete ({row['complete_rate']}); not attempted {row['not_attempted']}, "
                f"error {row['error']}, timed out {row['timed_out']}")
        if row["kind"] == "predict":
            line += (f"; predictions {row['predictions'] or 'none'}, right "
                     f"{row['predictions_right']} of {row['predictions_checked']} checked")
        elif row["top_misconceptions"]:
            line += f"\n    most often: {row['top_misconceptions']}"
        lines.append(line)
    return "\n".join(lines)


def grade_dir_command(directory: Path, *, root: Path = ROOT, json_path: str | None = None,
                      csv_path: str | None = None, workers: int | None = None,
                      timeout: float | None = None, time_limit: float | None = None,
                      say: Say = print) -> int:
    """The CLI command: grade, write JSON and CSV, print the summary. Exit 0 when every item of
    every submission is complete, 1 otherwise (BatchError: exit 2)."""
    csv_target = Path(csv_path) if csv_path else (
        Path(json_path).with_name(Path(json_path).stem + "-summary.csv") if json_path
        else Path("grade-dir-summary.csv"))
    for target in ([Path(json_path)] if json_path else []) + [csv_target]:
        if not target.parent.is_dir():
            raise BatchError(f"{target}: its folder does not exist")
    results = grade_class(directory, root=root, workers=workers, timeout=timeout,
                          time_limit=time_limit, say=say)
    rows = summary_rows(results)
    try:
        if json_path:
            write_json_atomic(Path(json_path), results.gradescope())
        write_csv_atomic(csv_target, rows)
    except OSError as err:
        raise BatchError(f"cannot write the results: {err}") from None
    say("")
    say(summary_text(rows))
    count = len(results.by_submission)
    say(f"\nGraded {count} submission(s) in {results.seconds:.1f} s; summary: {csv_target}"
        + (f"; Gradescope results: {json_path}" if json_path else ""))
    complete = all(r.passed for found in results.by_submission.values() for r in found.values())
    return 0 if complete else 1
