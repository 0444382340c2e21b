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

from graders.authoring import templating
from graders.instructor.autograder_run import DEFAULT_ROOT, LEARNER_USER, ROOT_ENV
from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.profiles import KEY_FILE, use_course_key

ZIP_NAME = "autograder.zip"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)         # fixed: the same sources give the same zip bytes
EXECUTABLE = ("setup.sh", "run_autograder")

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

TEMPLATES = Path(__file__).resolve().parent / "templates"   # the bundle's generated files


def render(template: str, **values: object) -> str:
    """A file of the bundle from its template in TEMPLATES (graders.authoring.templating)."""
    return templating.render(TEMPLATES / template, **values)


def setup_sh() -> str:
    """setup.sh: what Gradescope runs once to build the image."""
    return render("setup.sh.j2", learner=LEARNER_USER, lock=GRADING_LOCK,
                  imports=", ".join(GRADING_IMPORTS))


def run_autograder() -> str:
    """run_autograder: what Gradescope runs for every submission."""
    return render("run_autograder.j2", root=f"${{{ROOT_ENV}:-{DEFAULT_ROOT}}}",
                  root_env=ROOT_ENV, default_root=DEFAULT_ROOT)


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
    texts = _generated(root, exercises, points)
    files = [f for f in files if f not in texts]
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    except OSError as err:
        raise AutograderError(f"--out {out}: cannot write there ({err.strerror})") from None
    try:
        names = _staged(stage, root, files, texts)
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


def _generated(root: Path, exercises: list[Exercise], points: float) -> dict[str, str]:
    """The bundle's files written here, not copied: {name: text}."""
    return {
        "setup.sh": setup_sh(),
        GRADING_LOCK: grading_lock((root / "requirements.lock").read_text(encoding="utf-8")),
        "run_autograder": run_autograder(),
        "GRADESCOPE.md": render(
            "GRADESCOPE.md.j2", zip=ZIP_NAME, points=f"{points:g}",
            per_exercise=", ".join(f"{e.id} {e.points:g}" for e in exercises)),
    }


def _staged(stage: Path, root: Path, files: list[str], texts: dict[str, str]) -> list[str]:
    """The bundle's files and its zip, written into `stage`; the names the zip holds."""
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
    return names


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
