"""A Gradescope autograder for the chapter (its "zip upload" autograder format).

    python -m graders autograder --out DIR          write the bundle: DIR/autograder.zip
    python -m graders.instructor.autograder run     what DIR/run_autograder runs per submission

The bundle holds `setup.sh` (run once, as root, when Gradescope builds the image: Python 3.11,
bubblewrap, make, then `make setup` and a user of its own for learner code), `run_autograder`
(run for every submission) and the project's tracked files, all at the zip's root, which
Gradescope unpacks into /autograder/source.

`run` grades /autograder/submission (a flat upload of the exercise files, or a whole
checkout, possibly wrapped in one folder) with the same trusted grader as `grade-dir`
(graders/instructor/batch.py): the submission's code runs only in evaluator children, the
verdicts are decided here. It writes one results.json object, atomically, into
/autograder/results/. The root is `--root` or $Z2R_AUTOGRADER_ROOT (a test points it at a
temporary tree shaped like /autograder).

Isolation. bubblewrap when it can make namespaces. Gradescope runs each submission in a Docker
container as root, where it often cannot; then each evaluator child drops to a uid of its own
(the `z2r-learner` user setup.sh makes; `--uid`), results/ is made not writable by it, the
harness's own files unreadable by it, and every process of that uid is killed before
results.json is written. That mode has no network isolation, and the learner's output says
which mode graded them. Without either (not root, no bwrap), code is not run at all: the code
exercises get an error result saying why, never an unconfined run.

A grader error never costs a learner silently: whatever breaks, results.json is written and
its output names what happened (run_autograder writes one itself if this program cannot).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import hashlib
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
import zipfile
from collections.abc import Callable
from pathlib import Path

from graders.metadata import (
    ROOT,
    VISIBILITIES,
    Exercise,
    MetadataError,
    find_exercises,
)
from graders.results import ExerciseResult, write_json_atomic

DEFAULT_ROOT = "/autograder"
ROOT_ENV = "Z2R_AUTOGRADER_ROOT"
SANDBOX_ENV = "Z2R_AUTOGRADER_SANDBOX"   # auto (default), bubblewrap or uid
UID_ENV = "Z2R_AUTOGRADER_UID"           # the learner user's name or number
LEARNER_USER = "z2r-learner"
MODES = ("auto", "bubblewrap", "uid")
ZIP_NAME = "autograder.zip"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)         # fixed: the same sources give the same zip bytes
EXECUTABLE = ("setup.sh", "run_autograder")
# The harness parts an evaluator child needs to read when it runs as the learner uid; the
# rest of /autograder/source is closed to it.
OPEN_FOR_LEARNER = {".venv": None, "reference": None, "graders": {"evaluator"}}
# Gradescope's visibilities, from least to most restrictive (stdout takes the strictest).
STRICTNESS = {"visible": 0, "after_due_date": 1, "after_published": 2, "hidden": 3}
KILL_WAIT_S = 5.0
SHARED_FOLDERS = ("/tmp", "/var/tmp", "/dev/shm")   # writable by the learner uid

Say = Callable[[str], None]


class AutograderError(Exception):
    """Bad usage or a bundle that cannot be written (exit 2)."""


# ---- the bundle ------------------------------------------------------------------------------
SETUP_SH = r"""#!/usr/bin/env bash
# Gradescope runs this once, as root, while it builds the autograder image (Ubuntu base image;
# the zip is unpacked in /autograder/source). Written by `python -m graders autograder`.
set -euo pipefail
cd /autograder/source
export DEBIAN_FRONTEND=noninteractive

apt-get update -qq
# bubblewrap: the evaluator's sandbox; make: `make setup`; git: pip's VCS pins, if any.
apt-get install -y -qq --no-install-recommends bubblewrap make git ca-certificates

# The base image has no Python 3.11: Ubuntu 22.04 ships it in universe, other releases get it
# from the deadsnakes archive.
if ! apt-get install -y -qq --no-install-recommends python3.11 python3.11-venv python3.11-dev; then
    apt-get install -y -qq --no-install-recommends software-properties-common gpg-agent
    add-apt-repository -y ppa:deadsnakes/ppa
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends python3.11 python3.11-venv python3.11-dev
fi

# The pinned environment, exactly as `make` builds it on an instructor's machine.
make setup PYTHON=python3.11

# A user of its own for learner code, used when bubblewrap cannot make namespaces here.
id -u __LEARNER__ >/dev/null 2>&1 || \
    useradd --system --user-group --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin __LEARNER__

# Fail the build now, not the first learner's run, when the environment cannot grade.
.venv/bin/python -c "import torch, hypothesis, graders.grading" >/dev/null
if .venv/bin/python -c "import sys; from graders.evaluator.sandbox import unavailable as u; \
p = u(); print(p or 'bubblewrap works'); sys.exit(1 if p else 0)"; then
    echo "setup.sh: the bubblewrap sandbox works in this image"
else
    echo "setup.sh: no bubblewrap sandbox here; learner code will run as __LEARNER__"
fi
"""

RUN_AUTOGRADER = r"""#!/usr/bin/env bash
# Gradescope copies this to /autograder/run_autograder and runs it, as root, for every
# submission. Written by `python -m graders autograder`. $Z2R_AUTOGRADER_ROOT replaces
# /autograder (the harness's own test runs it against a temporary tree).
set -u
STARTED=$(date +%s)
ROOT="${Z2R_AUTOGRADER_ROOT:-/autograder}"
SOURCE="$ROOT/source"
RESULTS="$ROOT/results"
mkdir -p "$RESULTS"
rm -f "$RESULTS/results.json"   # only this run's verdict may be uploaded

cd "$SOURCE" && "$SOURCE/.venv/bin/python" -m graders.instructor.autograder run --root "$ROOT"
status=$?

if [ ! -s "$RESULTS/results.json" ]; then
    # The grader itself could not run: a result that says so, never silence. (Fixed text:
    # this must work when Python does not.)
    tmp="$RESULTS/.results.json.fallback.$$"
    msg="The autograder itself failed (exit status $status) before it could grade your"
    msg="$msg submission. This is a problem of the grading setup, not a verdict on your work:"
    msg="$msg tell your instructor, who can see what happened in this run's log and regrade"
    msg="$msg it once it is fixed."
    seconds=$(( $(date +%s) - STARTED ))
    [ "$seconds" -ge 1 ] || seconds=1
    cat > "$tmp" <<EOF
{"score": 0.0,
 "execution_time": $seconds,
 "output": "$msg",
 "output_format": "text",
 "visibility": "visible",
 "stdout_visibility": "hidden",
 "tests": [{"name": "autograder: the grader ran", "status": "failed", "number": "0.1",
            "tags": ["grader-error"], "visibility": "visible",
            "output": "The grading program stopped with exit status $status; see the log."}],
 "extra_data": {"grader_error": true, "exit_status": $status}}
EOF
    mv -f "$tmp" "$RESULTS/results.json"
fi
exit 0
"""

BUNDLE_README = """# Gradescope autograder: Chapter 1.4 (Generative Policies I: Diffusion)

Written by `python -m graders autograder --out DIR`. Upload `{zip}` as a "Zip file upload"
autograder (it holds `setup.sh`, `run_autograder` and the project's tracked files at its root).

Settings for the assignment:
- Total points: {points:g} ({per_exercise}).
- Memory: at least 2 GB (Gradescope's default of 768 MB is too little: two processes import
  torch, the trusted grader and the evaluator that runs the learner's code; their resident
  memory peaked at about 1.1 GB together when measured); CPU: 1 or more; timeout: 10 minutes
  is ample (a submission took 10-25 s on a busy 2-core machine).
- Base image: Ubuntu (22.04 is the default); `setup.sh` installs Python 3.11, bubblewrap and
  make, then runs `make setup` (about 6 GB: torch ships as a CUDA build that runs on the CPU).

Learners upload their exercise files (flat, drag and drop), or a zip or repository of their
checkout (with `.z2r/` for the predict-then-run exercises; `ex1.json`, `ex2.json` from
`.z2r/predictions/` are accepted flat as well). Which checks a learner sees before the due
date is each exercise's `EXERCISE["visibility"]` (graders/metadata.py).
"""


def tracked_files(root: Path) -> list[str]:
    """The project's tracked files (git ls-files), as relative POSIX paths, regular files
    only (.venv, outputs/ and other untracked things never go into a bundle)."""
    try:
        done = subprocess.run(["git", "-C", str(root), "ls-files", "-z"], capture_output=True,
                              timeout=60)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise AutograderError(f"cannot list the tracked files with git ({err})") from None
    if done.returncode != 0:
        detail = done.stderr.decode("utf-8", "replace").strip().splitlines()
        why = detail[-1] if detail else "git failed"
        raise AutograderError(f"{root} is not a git checkout ({why}): the bundle holds the "
                              "tracked files, so it needs one")
    names = [n for n in done.stdout.decode("utf-8", "surrogateescape").split("\0") if n]
    return sorted(n for n in names if (root / n).is_file() and not (root / n).is_symlink())


def check_visibility(exercises: list[Exercise]) -> None:
    """Every check a "visibility" names must be one of the exercise's checks (the keys of its
    property suite); a misspelt key would otherwise leave that check visible unnoticed."""
    from graders.grading import GraderUnavailable, suite_for
    for exercise in exercises:
        named = exercise.visibility_checks()
        if not named:
            continue
        if exercise.kind == "predict":
            raise AutograderError(f"{exercise.relpath()}: EXERCISE['visibility'] names checks, "
                                  "but a predict-then-run exercise has one: give a single "
                                  "value")
        try:
            keys = [p.key for p in suite_for(exercise).properties]
        except GraderUnavailable as err:
            raise AutograderError(str(err)) from None
        unknown = sorted(set(named) - set(keys))
        if unknown:
            raise AutograderError(f"{exercise.relpath()}: EXERCISE['visibility'] names "
                                  f"{', '.join(map(repr, unknown))}, not a check of "
                                  f"{exercise.id} (its checks: {', '.join(keys)})")


def _zip_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, ZIP_DATE)
    mode = 0o755 if name in EXECUTABLE else 0o644
    info.external_attr = (stat.S_IFREG | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def write_bundle(out: Path, root: Path = ROOT, say: Say = print) -> Path:
    """Write the bundle into `out` (a new or empty folder): setup.sh, run_autograder, a
    README, the tracked files, and autograder.zip holding all of them. Built in a temporary
    sibling folder and renamed into place, so a failed run leaves nothing half written."""
    out = Path(out).absolute()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise AutograderError(f"--out {out}: exists and is not an empty folder; give a new one")
    if not out.parent.is_dir():
        raise AutograderError(f"--out {out}: its folder {out.parent} does not exist")
    try:
        exercises = find_exercises(root)
    except MetadataError as err:
        raise AutograderError(str(err)) from None
    if not exercises:
        raise AutograderError(f"no exercises under {root / 'exercises'}: nothing to grade")
    check_visibility(exercises)
    files = [f for f in tracked_files(root) if f not in EXECUTABLE]
    modified = _modified(root)
    points = sum(e.points for e in exercises)
    texts = {
        "setup.sh": SETUP_SH.replace("__LEARNER__", LEARNER_USER),
        "run_autograder": RUN_AUTOGRADER,
        "GRADESCOPE.md": BUNDLE_README.format(
            zip=ZIP_NAME, points=points,
            per_exercise=", ".join(f"{e.id} {e.points:g}" for e in exercises)),
    }
    files = [f for f in files if f not in texts]
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    except OSError as err:
        raise AutograderError(f"--out {out}: cannot write there ({err.strerror})") from None
    try:
        for rel in files:
            dest = stage / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(root / rel, dest)
            os.chmod(dest, 0o644)
        for name, text in texts.items():
            (stage / name).write_text(text, encoding="utf-8")
            os.chmod(stage / name, 0o755 if name in EXECUTABLE else 0o644)
        names = sorted([*texts, *files])
        with zipfile.ZipFile(stage / ZIP_NAME, "w") as archive:
            for name in names:
                archive.writestr(_zip_info(name), (stage / name).read_bytes())
        if out.exists():
            out.rmdir()
        os.replace(stage, out)
    except OSError as err:
        shutil.rmtree(stage, ignore_errors=True)
        raise AutograderError(f"--out {out}: cannot write the bundle ({err})") from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    digest = hashlib.sha256((out / ZIP_NAME).read_bytes()).hexdigest()
    say(f"wrote {out / ZIP_NAME}: {len(names)} files, "
        f"{(out / ZIP_NAME).stat().st_size / 1e6:.1f} MB, sha256 {digest[:16]}")
    say(f"  setup.sh, run_autograder and GRADESCOPE.md (the assignment's settings) beside it; "
        f"total points {points:g}")
    if modified:
        say(f"  note: {len(modified)} tracked file(s) have uncommitted changes; the bundle "
            f"holds them as they are on disk ({', '.join(modified[:5])}"
            + (", ..." if len(modified) > 5 else "") + ")")
    return out / ZIP_NAME


def _modified(root: Path) -> list[str]:
    with contextlib.suppress(OSError, subprocess.TimeoutExpired):
        done = subprocess.run(["git", "-C", str(root), "diff", "--name-only", "HEAD"],
                              capture_output=True, text=True, timeout=60)
        if done.returncode == 0:
            return [line for line in done.stdout.splitlines() if line]
    return []


def autograder_command(args: argparse.Namespace) -> int:
    """`python -m graders autograder --out DIR` (graders/cli.py dispatches here)."""
    try:
        write_bundle(Path(args.out), Path(getattr(args, "root", ROOT)))
    except AutograderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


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
            return ("Your code ran in a bubblewrap sandbox: its own user, process and network "
                    "namespaces (no network), a read-only view of Python, nothing of the "
                    "grader.")
        if self.mode == "uid":
            return ("This grading container cannot make a sandbox, so your code ran as an "
                    f"unprivileged user of its own (uid {self.run_as[0]}): it could read Python, "
                    "the chapter's reference program and the evaluator, but no other file of "
                    "the grader, and not write its results; every process it started was "
                    "stopped before the results were written. It had network access.")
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
    return Isolation("uid", run_as=(uid, gid))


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
def effective_submission(submission: Path) -> Path:
    """The folder to grade: the submission, or the one folder it holds when it is a zip or a
    repository of a checkout wrapped in a folder."""
    from graders.instructor.batch import is_submission
    if not submission.is_dir() or is_submission(submission):
        return submission
    visible = [p for p in submission.iterdir()
               if not p.name.startswith(".") and p.name != "__MACOSX"]
    folders = [p for p in visible if p.is_dir() and not p.is_symlink()]
    if len(folders) == 1 and is_submission(folders[0]):
        return folders[0]
    return submission


def _flat_records(folder: Path, exercises: list[Exercise],
                  results: dict[str, ExerciseResult]) -> None:
    """A prediction record uploaded flat (`ex1.json` beside the code files, as a drag and
    drop upload leaves it) is graded as if it were `.z2r/predictions/ex1.json`."""
    from graders.evaluator import copy_regular
    from graders.instructor.batch import grade_record
    for exercise in exercises:
        flat = folder / f"{exercise.id}.json"
        if exercise.kind != "predict" or results[exercise.id].state != "not_attempted" \
                or not os.path.lexists(flat):
            continue
        with tempfile.TemporaryDirectory(prefix="z2r-flat-") as tmp:
            staged = Path(tmp) / "submission"
            (staged / ".z2r" / "predictions").mkdir(parents=True)
            problem = copy_regular(flat, staged / ".z2r" / "predictions" / flat.name)
            if problem:
                from graders.results import no_score
                results[exercise.id] = no_score(exercise, f"{flat.name} {problem}",
                                                    state="error")
                continue
            result = grade_record(staged, exercise)
        for test in result.tests:
            test.output = test.output.replace("submission/.z2r/predictions/", "")
        result.message = result.message.replace("submission/.z2r/predictions/", "")
        result.extra_data["file"] = flat.name
        results[exercise.id] = result


def grade_submission(submission: Path, isolation: Isolation, *, root: Path = ROOT,
                     timeout: float | None = None, say: Say = print
                     ) -> tuple[list[Exercise], dict[str, ExerciseResult], str]:
    """Grade one submission folder: (exercises, {id: result}, the folder's path as shown)."""
    from graders.instructor.batch import grade_class, grade_record, locate_file, not_submitted
    from graders.results import no_score
    exercises = find_exercises(root)
    folder = effective_submission(submission)
    shown = folder.relative_to(submission).as_posix() if folder != submission else ""
    if not submission.is_dir():
        message = ("No submission folder was found, so there was nothing to grade; submit "
                   "your exercise files again.")
        return exercises, {e.id: no_score(e, message, state="not_attempted")
                           for e in exercises}, shown
    if isolation.mode == "none":
        found: dict[str, ExerciseResult] = {}
        for exercise in exercises:  # records are plain data: read even without a sandbox
            if exercise.kind == "predict":
                found[exercise.id] = grade_record(folder, exercise)
                continue
            path, problem = locate_file(folder, exercise)
            found[exercise.id] = (not_submitted(exercise) if path is None and not problem else
                                  no_score(exercise, isolation.learner_text()))
        _flat_records(folder, exercises, found)
        return exercises, found, shown
    graded = grade_class(folder, root=root, workers=1, timeout=timeout,
                         sandbox=isolation.mode == "bubblewrap", say=say,
                         run_as=isolation.run_as, sandbox_label=isolation.label, single=True)
    found = next(iter(graded.by_submission.values()))
    _flat_records(folder, exercises, found)
    return exercises, found, shown


# ---- results.json ----------------------------------------------------------------------------
def check_keys(exercise: Exercise, result: ExerciseResult) -> list[str | None]:
    """The property key behind each of `result.tests` (None where a test is not a property:
    an exercise that could not be graded has one test standing for all its checks)."""
    if exercise.kind == "predict":
        return [None] * len(result.tests)
    try:
        from graders.grading import suite_for
        properties = suite_for(exercise).properties
    except Exception:  # an unloadable suite already shows as an error result
        return [None] * len(result.tests)
    by_title = {p.title: p.key for p in properties}
    return [by_title.get(t.name) for t in result.tests]


def _strictest(values: list[str]) -> str:
    return max(values, key=STRICTNESS.__getitem__) if values else "visible"


def _exercise_line(result: ExerciseResult) -> str:
    return f"{result.exercise} — {result.title}" if result.title else result.exercise


def gradescope_autograder_results(exercises: list[Exercise], found: dict[str, ExerciseResult],
                                  isolation: Isolation, seconds: float, shown: str = "",
                                  notes: list[str] | None = None) -> dict:
    """One results.json object in Gradescope's autograder format: every field its
    specification defines is used on purpose, none it does not define is written."""
    tests: list[dict] = []
    lines: list[str] = []
    visible_points = [0.0, 0.0]
    deferred = False
    errors = []
    for exercise in exercises:
        result = found[exercise.id]
        keys = check_keys(exercise, result)
        seen = [exercise.visibility(k) for k in keys]
        all_visible = all(v == "visible" for v in seen)
        deferred |= not all_visible
        for index, (test, key, visibility) in enumerate(zip(result.tests, keys, seen,
                                                            strict=True), start=1):
            name = test.name if test.name.startswith(exercise.id) \
                else f"{exercise.id}: {test.name}"
            # Gradescope's status follows the points (a check that held in a not-attempted
            # exercise earned nothing, so it is not "passed").
            status = "passed" if test.passed and test.score >= test.max_score else "failed"
            tags = [exercise.id, exercise.kind, key or "grading"]
            if result.state == "error":
                tags.append("grader-error")
            if result.extra_data.get("timed_out"):
                tags.append("timed-out")
            tests.append({"name": name, "number": f"{exercise.number}.{index}",
                          "score": test.score, "max_score": test.max_score, "status": status,
                          "output": test.output, "tags": tags, "visibility": visibility,
                          "extra_data": {"exercise": exercise.id, "check": key,
                                         "state": result.state}})
            if visibility == "visible":
                visible_points[0] += test.score
                visible_points[1] += test.max_score
        lines += ["", _exercise_line(result)]
        if all_visible:
            lines.append(f"  {result.summary()}")
            # The message once: an exercise graded as one test already shows it there.
            if result.message and not (len(result.tests) == 1 and result.tests[0].output.strip()
                                       == result.message.strip()):
                lines += ["  " + line if line else "" for line in result.message.splitlines()]
            elif result.message:
                lines.append(f"  {result.message.strip().splitlines()[0]} (details in its test "
                             "below)")
        else:
            later = sum(v != "visible" for v in seen)
            lines.append(f"  {len(seen) - later} of its {len(seen)} checks are shown now; the "
                         "others, and this exercise's report, when your instructor releases "
                         "them.")
            # Its report goes into an entry of its own, shown when its strictest check is.
            tests.append({"name": f"{exercise.id}: report", "number": f"{exercise.number}.0",
                          "status": "passed" if result.passed else "failed",
                          "output": f"{result.summary()}\n\n{result.message}".rstrip(),
                          "tags": [exercise.id, exercise.kind, "report"],
                          "visibility": _strictest(seen),
                          "extra_data": {"exercise": exercise.id, "state": result.state}})
        if result.extra_data.get("file"):
            lines.append(f"  Graded file: {result.extra_data['file']}")
        if result.next_step and not result.passed:
            lines.append(f"  Next, on your machine: {result.next_step}")
        if result.state == "error":
            errors.append(exercise.id)
    done = sum(found[e.id].passed for e in exercises)
    score = round(sum(found[e.id].score for e in exercises), 6)
    total = round(sum(found[e.id].max_score for e in exercises), 6)
    head = ["Chapter 1.4, Generative Policies I: Diffusion — autograder"]
    if errors:
        head.append(f"GRADER ERROR in {', '.join(errors)}: those could not be graded (what "
                    "happened is said below). If the cause is not in your files, it is a "
                    "problem of the grading setup, not a verdict on your work: your instructor "
                    "sees it tagged grader-error and can regrade once it is fixed.")
    if deferred:
        head.append(f"{done} of {len(exercises)} exercises graded complete so far; the checks "
                    f"shown now give {visible_points[0]:g} of their {visible_points[1]:g} "
                    "points. Some checks are shown after the due date (or when grades are "
                    "published).")
    else:
        head.append(f"{done} of {len(exercises)} exercises complete: {score:g} of {total:g} "
                    "points.")
    head.append(isolation.learner_text())
    if shown:
        head.append(f"Graded the folder {shown}/ of your upload.")
    head += notes or []
    stdout_visibility = _strictest([t["visibility"] for t in tests])
    extra = {e.id: {"state": found[e.id].state, "kind": e.kind, **found[e.id].extra_data,
                    "max_score": found[e.id].max_score} for e in exercises}
    return {
        "score": score,
        "execution_time": max(1, math.ceil(seconds)),
        "output": "\n".join(head + lines).strip() + "\n",
        "output_format": "text",
        "test_output_format": "text",
        "test_name_format": "text",
        "visibility": "visible",
        # The log names every check, so it is shown no sooner than the most hidden one.
        "stdout_visibility": stdout_visibility,
        "extra_data": {"max_score": total, "sandbox": isolation.label, "exercises": extra},
        "tests": tests,
    }


def _error_everywhere(exercises: list[Exercise], message: str) -> dict[str, ExerciseResult]:
    from graders.results import no_score
    return {e.id: no_score(e, message) for e in exercises}


def run(root: Path, *, mode: str = "auto", uid_spec: str = LEARNER_USER,
        timeout: float | None = None, say: Say = print) -> int:
    """Grade root/submission and write root/results/results.json (always, whatever breaks).
    Exit 0 when results.json was written."""
    start = time.monotonic()
    root = Path(root).absolute()
    results_dir = root / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    target = results_dir / "results.json"
    source = ROOT
    exercises: list[Exercise] = []
    notes: list[str] = []
    isolation = Isolation("none", "the grader stopped before it chose a sandbox")
    try:
        exercises = find_exercises(source)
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
                killed, alive = kill_uid(isolation.run_as[0])
                removed = remove_files_of(isolation.run_as[0])
                say(f"[autograder] processes of uid {isolation.run_as[0]} killed after "
                    f"grading: {killed}; still alive: {len(alive)}; its files removed from "
                    f"{', '.join(SHARED_FOLDERS)}: {removed}")
                if alive:  # they cannot write results/, but the instructor should know
                    notes.append(f"Warning: {len(alive)} process(es) your code started could "
                                 "not be stopped.")
        archives = sorted(p.name for p in (root / "submission").glob("*.zip"))
        if archives and all(r.state == "not_attempted" for r in found.values()):
            # nothing found but an archive: it is never unpacked here, and that is said
            notes.append(f"Your upload holds {', '.join(archives)} and nothing else this "
                         "autograder grades: archives inside an upload are not unpacked. "
                         "Upload the files themselves, or the zip on its own.")
    except Exception as err:  # the grader broke: every exercise says so, nothing is silent
        say("[autograder] the grader broke:\n" + traceback.format_exc())
        if not exercises:
            data = _fallback(f"{type(err).__name__}: {err}", time.monotonic() - start)
            write_json_atomic(target, data)
            return 0
        found = _error_everywhere(exercises, f"The grader broke while grading this submission "
                                  f"({type(err).__name__}: {err}).")
        shown = ""
    data = gradescope_autograder_results(exercises, found, isolation,
                                         time.monotonic() - start, shown, notes)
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
        prog="python -m graders.instructor.autograder",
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


__all__ = ["VISIBILITIES", "autograder_command", "gradescope_autograder_results", "run",
           "write_bundle"]
