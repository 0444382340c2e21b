"""A Gradescope autograder for the chapter (its "zip upload" autograder format).

    python -m graders autograder --out DIR          write the bundle: DIR/autograder.zip
    python -m graders.instructor.autograder_run run   what DIR/run_autograder runs per submission

The bundle holds `setup.sh` (run once, as root, when Gradescope builds the image: Python 3.11
and bubblewrap from apt, a venv of the grading share of requirements.lock, written beside it as
requirements-autograder.lock, and a user of its own for learner code), `run_autograder` (run
for every submission) and the project's tracked files, all at the zip's root, which Gradescope
unpacks into /autograder/source. `python -m bench.image` builds that image on a clean Debian 12
root filesystem and grades three uploads in it (GRADESCOPE.md gives its figures).

What `run_autograder` does for each submission, and how learner code is isolated on
Gradescope's containers, is graders/instructor/autograder_run.py.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

from graders.metadata import (
    ROOT,
    Exercise,
    MetadataError,
    find_exercises,
)
from graders.profiles import KEY_FILE, use_course_key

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

Say = Callable[[str], None]


class AutograderError(Exception):
    """Bad usage or a bundle that cannot be written (exit 2)."""


# ---- the bundle ------------------------------------------------------------------------------
# The share of requirements.lock the autograder installs: what grading imports (the trusted
# grader, the evaluator child, the toy runs of reference/diffusion.py and its pictures), with
# everything the lock says those need ("# via"), at the lock's pins and hashes. The rest of the
# lock (lerobot and its tools, the page's and the tests' packages) is never imported when a
# submission is graded.
GRADING_ROOTS = ("torch", "numpy", "hypothesis", "tqdm", "markupsafe")
# Reached from the roots, yet never loaded when grading: triton is torch's compiler backend
# (torch.compile), about 0.9 GB, and torch imports without it.
GRADING_LEAVES_OUT = ("triton",)
GRADING_LOCK = "requirements-autograder.lock"
# What setup.sh imports to fail the image's build, not the first learner's run, when the
# environment cannot grade.
GRADING_IMPORTS = ("torch", "hypothesis", "graders.grading", "graders.instructor.autograder_run",
                   "reference.diffusion")

SETUP_SH = r"""#!/usr/bin/env bash
# Gradescope runs this once, as root, while it builds the autograder image (an Ubuntu base
# image; the zip is unpacked in /autograder/source). Written by `python -m graders autograder`.
# Tried on a clean Debian 12 root filesystem, namespaces refused as in a container (see
# GRADESCOPE.md: bench/image.py).
set -euo pipefail
cd /autograder/source
export DEBIAN_FRONTEND=noninteractive

apt-get update -qq
# bubblewrap: the evaluator's sandbox (where namespaces can be made); ca-certificates: pip's
# downloads over HTTPS (a minimal base image has none).
apt-get install -y -qq --no-install-recommends bubblewrap ca-certificates

# Python 3.11: Debian 12 and Ubuntu 22.04 (universe) ship it; other releases get it from the
# deadsnakes archive.
if ! apt-get install -y -qq --no-install-recommends python3.11 python3.11-venv; then
    apt-get install -y -qq --no-install-recommends software-properties-common gpg-agent
    add-apt-repository -y ppa:deadsnakes/ppa
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends python3.11 python3.11-venv
fi

# The grading share of the pinned environment (__LOCK__: the lock's own pins and hashes for
# what grading imports; the lerobot tools, the page's and the tests' packages stay out).
# --no-deps: the share is complete, and pip's resolver would ask for what it leaves out.
python3.11 -m venv .venv
.venv/bin/python -m pip install -q --no-cache-dir --require-hashes --no-deps -r __LOCK__

# A user of its own for learner code, used when bubblewrap cannot make namespaces here.
id -u __LEARNER__ >/dev/null 2>&1 || \
    useradd --system --user-group --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin __LEARNER__

# Fail the build now, not the first learner's run, when the environment cannot grade.
.venv/bin/python -c "import __IMPORTS__" >/dev/null
if .venv/bin/python -c "import sys; from graders.evaluator.sandbox import unavailable as u; \
p = u(); print(p or 'bubblewrap works'); sys.exit(1 if p else 0)"; then
    echo "setup.sh: the bubblewrap sandbox works in this image"
else
    echo "setup.sh: no bubblewrap sandbox here; learner code will run as __LEARNER__"
    # ... who must be able to run the venv's Python (the check every run makes, made now)
    .venv/bin/python -c "import sys; from graders.instructor.autograder_run import \
choose_isolation as c; i = c('uid', '__LEARNER__'); print('setup.sh:', i.problem or \
'__LEARNER__ can run the venv'); sys.exit(1 if i.problem else 0)"
fi
"""


def setup_sh() -> str:
    """setup.sh's text, its placeholders filled."""
    return (SETUP_SH.replace("__LEARNER__", LEARNER_USER).replace("__LOCK__", GRADING_LOCK)
            .replace("__IMPORTS__", ", ".join(GRADING_IMPORTS)))


def grading_lock(lock_text: str, roots: tuple[str, ...] = GRADING_ROOTS,
                 leave_out: tuple[str, ...] = GRADING_LEAVES_OUT) -> str:
    """The entries of a uv-compiled lock (its text) that `roots` need, copied verbatim (pins,
    hashes, "# via" lines), in the lock's order. Which package needs which is the lock's own
    "# via" annotation, so no resolver and no network is involved."""
    def norm(name: str) -> str:
        return re.sub(r"[-_.]+", "-", name).lower()

    entries: list[tuple[str, list[str]]] = []
    for line in lock_text.splitlines(keepends=True):
        if line[:1].isalnum():
            entries.append((norm(re.split(r"[=<>~!; \[]", line, maxsplit=1)[0]), [line]))
        elif entries and line[:1].isspace():   # an entry's hashes and "# via" lines
            entries[-1][1].append(line)
    needed_by: dict[str, set[str]] = {}
    for name, lines in entries:
        via = [ln.strip()[1:].strip() for ln in lines if ln.lstrip().startswith("#")]
        parents = set()
        for item in via:
            item = item.removeprefix("via").strip()
            if item:
                parents.add(norm(item.split(" ", 1)[0]))
        needed_by[name] = parents
    known = {name for name, _ in entries}
    missing = [r for r in roots if norm(r) not in known]
    if missing:
        raise AutograderError(f"requirements.lock has no {', '.join(missing)}: the autograder "
                              "needs it to grade")
    keep = {norm(r) for r in roots}
    skip = {norm(n) for n in leave_out}
    grew = True
    while grew:
        grew = False
        for name, parents in needed_by.items():
            if name not in keep and name not in skip and parents & keep:
                keep.add(name)
                grew = True
    return "".join("".join(lines) for name, lines in entries if name in keep)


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

cd "$SOURCE" && "$SOURCE/.venv/bin/python" -m graders.instructor.autograder_run run --root "$ROOT"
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
- Memory: 1 GB. A run's memory peaked at 656-664 MB resident for all its processes together
  (the trusted grader and the evaluator child each import torch), 663-680 MB counting page
  cache; under a 768 MB limit (Gradescope's default) a correct upload still scored 15/15 and the
  limit was never reached, under 512 MB its two code exercises were grader errors. 1 GB leaves
  room for a learner's function that allocates more than the reference does.
- CPU: 1 (not measured below that: the machine of the try below does not enforce CPU quotas);
  timeout: 10 minutes is ample (a run took 14-48 s there, a busy 2-core machine).
- Base image: Ubuntu (22.04 is the default). `setup.sh` installs Python 3.11 and bubblewrap from
  apt, then a venv of `requirements-autograder.lock`: the share of `requirements.lock` that
  grading imports, at the lock's pins and hashes (41 of its 136 packages, 4.9 GB; the whole
  lock is 6.9 GB). Most of it is torch's CUDA libraries (3.2 GB): the lock pins PyPI's torch
  2.14.1, a CUDA build, which does not import without them. A CPU-only torch wheel would avoid
  them, but PyTorch's own index could not be reached where this was measured, so it was not
  tried.

The image, tried (`python -m bench.image`, as root, 2026-12-22, four runs):
- Built from a clean Debian 12 (bookworm) root filesystem made by `debootstrap --variant=minbase`
  from Debian's archive (216 MB), the zip unpacked into /autograder/source, `setup.sh` run in it
  as root inside a simulated Docker container: its own PID and mount namespaces, Docker's
  default capabilities, and a system-call filter that refuses new namespaces as Docker's default
  seccomp profile does. bubblewrap could not sandbox there, so `setup.sh` set up (and checked)
  the learner-uid fallback, and every run below graded in it. One difference from Gradescope:
  the machine of the try reaches the package registries through a TLS-inspecting proxy, so the
  image was given that machine's local certificate authorities and PIP_CERT.
- Build: 5.4-9.2 min (debootstrap 1-3.6 min, `setup.sh` 3.8-5.6 min; a loaded machine, a fast
  network); the image 5.3 GB, its venv 4.9 GB.
- `run_autograder`: a correct upload 15/15, a wrong one 2/15 (ex3 and ex4 failing), a hostile
  one 9/15: its ex3 could not write results.json, read the harness's solutions, reach the
  network, or keep the daemon it started alive past the run (its heartbeats, written every
  0.5 s, stopped before run_autograder ended: the grader killed it); its ex4 passed.
- Not tried: Ubuntu itself and Gradescope's base image (neither can be fetched where this was
  measured), so `setup.sh`'s deadsnakes branch has never run; Gradescope's own harness around
  `run_autograder`; a container that mounts /sys/fs/cgroup (in the try it was absent, so the
  evaluator's per-child cgroup limits did not apply, only per-process limits and the container's
  memory limit).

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
    # the course's grading key, untracked by design: the autograder draws its examples from it
    use_course_key(root)
    files.append(KEY_FILE)
    modified = _modified(root)
    points = sum(e.points for e in exercises)
    texts = {
        "setup.sh": setup_sh(),
        GRADING_LOCK: grading_lock((root / "requirements.lock").read_text(encoding="utf-8")),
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
            os.chmod(dest, 0o600 if rel == KEY_FILE else 0o644)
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
        write_bundle(Path(args.out), Path(getattr(args, "root", None) or ROOT))
    except AutograderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0
