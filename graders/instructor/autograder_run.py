"""What `run_autograder` runs for every Gradescope submission:
`python -m graders.instructor.autograder_run run [--root DIR]`.

It grades /autograder/submission (a flat upload of the exercise files, or a whole checkout,
possibly wrapped in one folder) with the same trusted grader as `grade-dir`
(graders/instructor/batch.py): the submission's code runs only in evaluator children, the
verdicts are decided here. It writes one results.json object, atomically, into
/autograder/results/. The root is `--root` or $Z2R_AUTOGRADER_ROOT (a test points it at a
temporary tree shaped like /autograder). The bundle itself is graders/authoring/bundle.py.

Isolation. bubblewrap when it can make namespaces. Gradescope runs each submission in a Docker
container as root, where it often cannot; then each evaluator child drops to a uid of its own
(the `z2r-learner` user setup.sh makes; `--uid`), results/ is made not writable by it, the
harness's own files unreadable by it, the system-call filter of graders/evaluator/seccomp.py
keeps it off the network, and every process of that uid is killed before results.json is
written. The learner's output says which mode graded them, and each exercise's extra_data
"isolation" which parts of it held. Without either (not root, no bwrap), code is not run at
all: the code exercises get an error result saying why, never an unconfined run.

A grader error never costs a learner silently: whatever breaks, results.json is written and
its output names what happened (run_autograder writes one itself if this program cannot).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import math
import os
import pwd
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from graders.evaluator.text import escaped
from graders.instructor.autograder_results import gradescope_autograder_results
from graders.metadata import ROOT, Exercise, find_exercises, harness_root
from graders.profiles import keeps_the_key, use_course_key
from graders.results import ExerciseResult
from reference.atomic import write_json_atomic

Say = Callable[[str], None]

# The runner's contract with the bundle (graders/authoring/bundle.py writes setup.sh and
# run_autograder from these).
DEFAULT_ROOT = "/autograder"
ROOT_ENV = "Z2R_AUTOGRADER_ROOT"
SANDBOX_ENV = "Z2R_AUTOGRADER_SANDBOX"   # auto (default), bubblewrap or uid
UID_ENV = "Z2R_AUTOGRADER_UID"           # the learner user's name or number
LEARNER_USER = "z2r-learner"
MODES = ("auto", "bubblewrap", "uid")
# The harness parts an evaluator child needs to read when it runs as the learner uid; the
# rest of /autograder/source is closed to it.
OPEN_FOR_LEARNER = {".venv": None, "reference": None, "graders": {"evaluator"}}


KILL_WAIT_S = 5.0


SHARED_FOLDERS = ("/tmp", "/var/tmp", "/dev/shm")   # writable by the learner uid


# ---- isolation for one submission ------------------------------------------------------------
class Isolation:
    """How learner code runs: "bubblewrap", "uid" (a uid of its own, no namespaces) or
    "none" (it is not run: `problem` says why)."""

    def __init__(self, mode: str, problem: str = "", run_as: tuple[int, int] | None = None):
        self.mode, self.problem, self.run_as = mode, problem, run_as

    @property
    def label(self) -> str:
        if self.mode == "bubblewrap":
            return "bubblewrap"
        if self.mode == "uid":
            return f"uid {self.run_as[0]} (no namespaces available)"
        return "none (code not run)"

    def learner_text(self) -> str:
        if self.mode == "bubblewrap":
            return ("Your code ran in a bubblewrap sandbox as an unprivileged user, with its "
                    "own process and network namespaces (no network), a read-only view of "
                    "Python, nothing of the grader.")
        if self.mode == "uid":
            return ("This grading container cannot make a sandbox, so your code ran as an "
                    f"unprivileged user of its own (uid {self.run_as[0]}): it could read Python, "
                    "the chapter's reference program and the evaluator, but no other file of "
                    "the grader, and not write its results; every process it started was "
                    "stopped before the results were written. A system-call filter kept it off "
                    "the network (Unix sockets only) and the kernel's keyrings.")
        return (f"Your code was not run: {self.problem}. This is a problem of the grading "
                "setup, not of your work: tell your instructor.")


def _resolve_uid(spec: str) -> tuple[int, int]:
    if spec.isdigit():
        uid = int(spec)
        return uid, uid
    try:
        entry = pwd.getpwnam(spec)
    except KeyError:
        raise LookupError(f"there is no user {spec!r} (setup.sh creates {LEARNER_USER})"
                          ) from None
    return entry.pw_uid, entry.pw_gid


def processes_of(uid: int) -> list[int]:
    """The pids whose real, effective, saved or filesystem uid is `uid` (from /proc)."""
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            with open(f"/proc/{entry.name}/status", encoding="utf-8") as f:
                for line in f:
                    if line.startswith("Uid:"):
                        if uid in (int(v) for v in line.split()[1:5]):
                            found.append(int(entry.name))
                        break
    return found


def kill_uid(uid: int, wait_s: float = KILL_WAIT_S) -> tuple[int, list[int]]:
    """SIGKILL every process of the learner uid until none is left (a process that forks
    while it is being killed is caught on the next pass): (killed, still alive)."""
    killed: set[int] = set()
    deadline = time.monotonic() + wait_s
    while True:
        alive = processes_of(uid)
        if not alive or time.monotonic() > deadline:
            return len(killed), alive
        for pid in alive:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
                killed.add(pid)
        time.sleep(0.05)


def remove_files_of(uid: int, folders: tuple[str, ...] = SHARED_FOLDERS) -> int:
    """Delete what the learner uid left in the folders everyone may write to (a full /tmp
    must not stop results.json being written); never follows a link. Returns the count."""
    removed = 0
    for base in folders:
        for top, dirs, files in os.walk(base, followlinks=False):
            for name in list(dirs) + files:
                path = os.path.join(top, name)
                try:
                    if os.lstat(path).st_uid != uid:
                        continue
                    if name in dirs and not os.path.islink(path):
                        dirs.remove(name)
                        shutil.rmtree(path)
                    else:
                        os.unlink(path)
                    removed += 1
                except OSError:
                    continue
    return removed


def choose_isolation(mode: str, uid_spec: str) -> Isolation:
    """bubblewrap when it works (or is asked for), else a learner uid when this process is
    root, else nothing (the code exercises are then not run)."""
    from graders.evaluator.sandbox import unavailable
    missing = unavailable()
    if mode in ("auto", "bubblewrap") and not missing:
        return Isolation("bubblewrap")
    if mode == "bubblewrap":
        return Isolation("none", f"the bubblewrap sandbox was required, but {missing}")
    if os.geteuid() != 0:
        return Isolation("none", f"there is no sandbox here ({missing}) and the grader is not "
                         "root, so it cannot run your code as a user of its own")
    try:
        uid, gid = _resolve_uid(uid_spec)
    except LookupError as err:
        return Isolation("none", f"there is no sandbox here and {err}")
    if uid == 0 or gid == 0:
        return Isolation("none", "the learner user must not be root")
    busy = processes_of(uid)
    if busy:
        return Isolation("none", f"uid {uid} already runs {len(busy)} process(es) "
                         f"({', '.join(map(str, busy[:5]))}), so it is not a user of its own "
                         "for grading")
    problem = _cannot_run_python(uid, gid)
    if problem:
        return Isolation("none", problem)
    return Isolation("uid", run_as=(uid, gid))


def _cannot_run_python(uid: int, gid: int, python: str = sys.executable) -> str:
    """'' when uid:gid can start `python` (this interpreter) and find torch in it, as an
    evaluator child running as that uid must; else why not (say, a Python under a folder only
    root enters)."""
    find = "import importlib.util, sys; sys.exit(importlib.util.find_spec('torch') is None)"
    try:
        done = subprocess.run([python, "-I", "-c", find], user=uid, group=gid,
                              extra_groups=[], cwd="/", stdin=subprocess.DEVNULL,
                              capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as err:
        return (f"the learner uid {uid} cannot start {python} ({type(err).__name__}: "
                f"{err}); install Python where every user may read and run it")
    if done.returncode != 0:
        return (f"the learner uid {uid} can start {python} but cannot import torch "
                "from it; the venv must be readable by every user")
    return ""


def _close_for_others(path: Path) -> None:
    """o-rwx on `path` (never through a symlink)."""
    info = os.lstat(path)
    if not stat.S_ISLNK(info.st_mode):
        os.chmod(path, stat.S_IMODE(info.st_mode) & ~0o007)


def harden(source: Path, submission: Path, results: Path) -> None:
    """Before learner code runs as the learner uid: results/ writable by root alone, the
    submission (copied into each evaluator's scratch) and the harness closed to others, but
    for what an evaluator child reads (the venv, reference/, graders/evaluator/)."""
    os.chown(results, 0, 0)
    os.chmod(results, 0o755)
    if submission.is_dir() and not submission.is_symlink():
        os.chmod(submission, 0o700)

    def walk(folder: Path, keep: dict) -> None:
        os.chmod(folder, 0o711)   # passable, not listable
        for entry in folder.iterdir():
            if entry.name not in keep:
                _close_for_others(entry)
            elif keep[entry.name] is not None and entry.is_dir() and not entry.is_symlink():
                walk(entry, dict.fromkeys(keep[entry.name]))
    walk(source, OPEN_FOR_LEARNER)


# ---- one submission --------------------------------------------------------------------------
def grade_submission(submission: Path, isolation: Isolation, *, root: Path = ROOT,
                     timeout: float | None = None, say: Say = print
                     ) -> tuple[list[Exercise], dict[str, ExerciseResult], str]:
    """Grade one submission folder: (exercises, {id: result}, the folder's path as shown).
    The upload is read by intake.py exactly as `grade-dir` reads one learner's folder."""
    from graders.instructor.batch import grade_class, submission_line
    from graders.instructor.intake import intake, submission_folder
    from graders.results import no_score
    exercises = find_exercises(root)
    folder = submission_folder(submission)
    shown = escaped(folder.relative_to(submission).as_posix()) if folder != submission else ""
    if not submission.is_dir():
        message = ("No submission folder was found, so there was nothing to grade; submit "
                   "your exercise files again.")
        return exercises, {e.id: no_score(e, message, state="not_attempted")
                           for e in exercises}, shown
    if isolation.mode == "none":
        found: dict[str, ExerciseResult] = {}
        with tempfile.TemporaryDirectory(prefix="z2r-intake-") as snapshots:
            for exercise in exercises:  # records are plain data: read even without a sandbox
                job = intake(submission, exercise, Path(snapshots))
                found[exercise.id] = job if isinstance(job, ExerciseResult) \
                    else no_score(exercise, isolation.learner_text())
        return exercises, found, shown
    graded = grade_class(submission, root=root, workers=1, timeout=timeout,
                         sandbox=isolation.mode == "bubblewrap", say=lambda line: None,
                         run_as=isolation.run_as, sandbox_label=isolation.label, single=True)
    name, found = next(iter(graded.by_submission.items()))
    say(f"[1/1] {submission_line(name, exercises, found)}")
    return exercises, found, shown


def _error_everywhere(exercises: list[Exercise], message: str) -> dict[str, ExerciseResult]:
    from graders.results import no_score
    return {e.id: no_score(e, message) for e in exercises}


@keeps_the_key   # the course's key while it grades, the caller's variable back afterwards
def run(root: Path, *, mode: str = "auto", uid_spec: str = LEARNER_USER,
        timeout: float | None = None, say: Say = print) -> int:
    """Grade root/submission and write root/results/results.json (always, whatever breaks).
    Exit 0 when results.json was written."""
    start = time.monotonic()
    root = Path(root).absolute()
    results_dir = root / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    target = results_dir / "results.json"
    # The exercises, graders and solutions are the bundle's own, whatever the submission holds
    source = harness_root()
    exercises: list[Exercise] = []
    notes: list[str] = []
    isolation = Isolation("none", "the grader stopped before it chose a sandbox")
    try:
        if source is None:
            raise RuntimeError(f"the graders at {ROOT} do not sit in a course checkout, so "
                               "there are no exercises to grade with")
        exercises = find_exercises(source)
        from graders.instructor.harness import class_folder_problem
        problem = class_folder_problem(root / "submission", source)
        if problem:
            raise RuntimeError(problem)
        use_course_key(source)   # the bundle carries the course's key (autograder.py)
        isolation = choose_isolation(mode, uid_spec)
        say(f"[autograder] {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M:%S} UTC; "
            f"source {source}; submission {root / 'submission'}; isolation: {isolation.label}"
            + (f" ({isolation.problem})" if isolation.problem else ""))
        if isolation.mode == "uid":
            harden(source, root / "submission", results_dir)
        try:
            exercises, found, shown = grade_submission(root / "submission", isolation,
                                                       root=source, timeout=timeout, say=say)
        finally:
            if isolation.mode == "uid":
                notes += _clear_learner_uid(isolation.run_as[0], say)
        notes += _archive_note(root / "submission", found)
    except Exception as err:  # the grader broke: every exercise says so, nothing is silent
        say("[autograder] the grader broke:\n" + traceback.format_exc())
        if not exercises:
            data = _fallback(f"{type(err).__name__}: {err}", time.monotonic() - start)
            write_json_atomic(target, data)
            return 0
        found = _error_everywhere(exercises, f"The grader broke while grading this submission "
                                  f"({type(err).__name__}: {err}).")
        shown = ""
    data = gradescope_autograder_results(exercises, found, isolation.label,
                                         isolation.learner_text(), time.monotonic() - start,
                                         shown, notes)
    try:
        write_json_atomic(target, data)
        os.chmod(target, 0o644)
    except OSError as err:  # run_autograder then writes its own result, which says so
        say(f"[autograder] cannot write {target}: {err}")
        return 1
    say(f"[autograder] wrote {target}: {data['score']:g} of "
        f"{data['extra_data']['max_score']:g} points in {data['execution_time']} s")
    for exercise in exercises:
        say(f"[autograder]   {found[exercise.id].summary()}")
    return 0


def _clear_learner_uid(uid: int, say: Say) -> list[str]:
    """Kill what the learner uid left running and remove its files; the note for the learner
    when something could not be stopped."""
    killed, alive = kill_uid(uid)
    removed = remove_files_of(uid)
    say(f"[autograder] processes of uid {uid} killed after grading: {killed}; still alive: "
        f"{len(alive)}; its files removed from {', '.join(SHARED_FOLDERS)}: {removed}")
    if alive:  # they cannot write results/, but the instructor should know
        return [f"Warning: {len(alive)} process(es) your code started could not be stopped."]
    return []


def _archive_note(submission: Path, found: dict[str, ExerciseResult]) -> list[str]:
    """Nothing found but an archive: it is never unpacked here, and that is said."""
    archives = sorted(p.name for p in submission.glob("*.zip"))
    if archives and all(r.state == "not_attempted" for r in found.values()):
        return [f"Your upload holds {', '.join(archives)} and nothing else this autograder "
                "grades: archives inside an upload are not unpacked. Upload the files "
                "themselves, or the zip on its own."]
    return []


def _fallback(problem: str, seconds: float) -> dict:
    """results.json when not even the exercises could be read."""
    return {"score": 0.0, "execution_time": max(1, math.ceil(seconds)),
            "output": f"The autograder could not start grading ({problem}). This is a problem "
                      "of the grading setup, not a verdict on your work: tell your instructor.",
            "output_format": "text", "visibility": "visible", "stdout_visibility": "hidden",
            "tests": [{"name": "autograder: the grader ran", "number": "0.1",
                       "status": "failed", "output": problem, "tags": ["grader-error"],
                       "visibility": "visible"}],
            "extra_data": {"grader_error": True}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m graders.instructor.autograder_run",
        description="Grade one Gradescope submission (what run_autograder runs).")
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run", help="grade ROOT/submission into ROOT/results/results.json")
    go.add_argument("--root", default=os.environ.get(ROOT_ENV, DEFAULT_ROOT),
                    help=f"the /autograder-shaped tree (default ${ROOT_ENV} or {DEFAULT_ROOT})")
    go.add_argument("--sandbox", choices=MODES, default=os.environ.get(SANDBOX_ENV, "auto"),
                    help=f"auto: bubblewrap when it works, else the learner uid (${SANDBOX_ENV})")
    go.add_argument("--uid", default=os.environ.get(UID_ENV, LEARNER_USER),
                    help=f"the learner user, name or number (${UID_ENV}; default "
                         f"{LEARNER_USER})")
    go.add_argument("--timeout", type=float, default=None,
                    help="seconds allowed for one exercise (default: grade-dir's)")
    args = parser.parse_args(argv)
    if args.sandbox not in MODES:
        parser.error(f"--sandbox must be one of {', '.join(MODES)}")
    return run(Path(args.root), mode=args.sandbox, uid_spec=str(args.uid), timeout=args.timeout)



if __name__ == "__main__":
    sys.exit(main())
