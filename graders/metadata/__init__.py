"""Exercise discovery and metadata, read from the files without running them.

Standard library only, no imports from `graders` (the package's own modules are imported
relatively): the page renderer loads this package from its folder, without `graders` or torch.
Its parts: this module (the course root, `Exercise`, finding the exercises and a draft's
record), `schema.py` (the EXERCISE literal's keys, `validate`) and `files.py` (a file read
without running it: `read_regular`, `read_literals`, `code_fingerprint`, `set_literal`).

Each exercise is one file `exercises/{suggested,promoted}/exN_<name>.py` holding a top-level
literal

    EXERCISE = {"id": "exN", "title": ..., "kind": "predict" | "bughunt" | "completion",
                "points": ..., "prompt": <Markdown>, "hint": <Markdown>, ...}

(schema.py lists every other key and who reads it), and optionally `PROMOTION = None`, the
promotion record a tool rewrites with `set_literal`. A candidate written by the exercise
generator (graders/authoring/draft/) has its record beside it, for the instructor only:
`exercises/drafts/exN.json`, `{"exercise": ID, "file": its file name, "generator": VERSION,
"kind": "bughunt" | "predict", "mutation" | "knob": {...}, "measurements": {...},
"overlaps": [...]}`, what was changed and what qualified it (it gives the answer away, so it is
never in the exercise file, and the learner release leaves the folder out). An exercise file
may still hold such a record as a `DRAFT = {...}` literal (a draft from before the record moved
out); it is read the same way, and the promotion gate and the release refuse it.
"""
from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

# MetadataError, the package's one error, is defined beside the reader that raises it first.
from .files import LITERALS, MetadataError, code_fingerprint, read_literals, read_regular
from .schema import DEFAULT_VISIBILITY, validate, validate_draft

ROOT_ENV = "Z2R_ROOT"
# The folder this code sits in: a course checkout when run from one (or installed editable),
# site-packages when installed as a wheel.
CODE_ROOT = Path(__file__).resolve().parents[2]


def is_course_root(path: Path) -> bool:
    """A course checkout: the chapter's data and the exercises folder are both there."""
    return (path / "chapter" / "chapter.toml").is_file() and (path / "exercises").is_dir()


def find_root(cwd: Path | None = None) -> Path | None:
    """The one place that decides which course checkout the commands act on.

    $Z2R_ROOT when set (even if it is no checkout: `root_problem` then says so); else the
    nearest folder at or above the current directory that is a course root, so an installed
    command acts on the checkout it is typed in; else the checkout this code belongs to; else
    None (an installed copy used outside any course)."""
    if os.environ.get(ROOT_ENV):
        return Path(os.environ[ROOT_ENV]).resolve()
    try:
        here = (cwd or Path.cwd()).resolve()
    except OSError:  # the current directory was removed
        here = None
    for folder in ([here, *here.parents] if here else []):
        if is_course_root(folder):
            return folder
    return CODE_ROOT if is_course_root(CODE_ROOT) else None


def harness_root() -> Path | None:
    """The course checkout the harness takes exercise metadata, graders and solutions from
    when it grades someone else's work (grade-dir, the Gradescope runner): $Z2R_ROOT when set
    (the instructor's choice), else the checkout this code belongs to, else None. Never the
    current directory: `grade-dir .` typed inside a submitted checkout must not grade with
    that checkout's metadata."""
    if os.environ.get(ROOT_ENV):
        return Path(os.environ[ROOT_ENV]).resolve()
    return CODE_ROOT if is_course_root(CODE_ROOT) else None


def root_problem(root: Path, needs: str = "exercises") -> str:
    """'' when `root` holds what a command `needs` (graders: exercises/; the page:
    chapter/chapter.toml), else one line saying what to do."""
    if (Path(root) / needs).exists():
        return ""
    if os.environ.get(ROOT_ENV):
        return (f"${ROOT_ENV} is {os.environ[ROOT_ENV]}, which holds no {needs}: point it at "
                "the course's checkout, or unset it")
    return (f"no course checkout here: neither {Path.cwd()} nor a folder above it holds "
            f"chapter/chapter.toml and exercises/ (and {root} has no {needs}). cd into the "
            f"course's checkout (or set {ROOT_ENV}=DIR) and run the command again")


# Decided once, at import; the commands check it with `root_problem` before they act. Without a
# checkout it falls back to CODE_ROOT so that importing never fails (e.g. in a sandbox).
ROOT = find_root() or CODE_ROOT
STATUSES = ("suggested", "promoted")
# The exercise configuration, toy only: the runs of the predict exercises, `graders run` and
# the generator's sweeps (seconds, not minutes). Defined here once; a predict exercise's RUNS
# holds a literal copy (its file is read, never imported), which tests/graders/test_metadata.py
# checks against this.
TOY_ARGV = ("--toy-only", "--seed", "0", "--denoising_steps", "50", "--model_dim", "64",
            "--device", "cpu")
TOY_CONFIG = {"toy_only": True, "seed": 0, "denoising_steps": 50, "model_dim": 64,
              "break_mode": ""}
TOY_TEXT = "50 denoising steps, a denoiser 64 units wide, seed 0, toy only"
FILE_PATTERN = re.compile(r"^(ex[0-9]+)_[a-z0-9_]+\.py$")


class ExerciseNotFound(LookupError):
    """An exercise id that is not in exercises/ (the message lists the valid ids)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Exercise:
    """One exercise file and its metadata (`meta` is the EXERCISE literal, unchanged)."""
    id: str
    path: Path
    status: str                    # "suggested" or "promoted"
    meta: dict
    promotion: Any = None          # the PROMOTION literal (None until promoted)
    root: Path | None = None       # the repository it was found in
    draft: dict | None = None      # a generator candidate's record (exercises/drafts/ID.json)

    @property
    def number(self) -> int:
        return int(self.id[2:])

    @property
    def kind(self) -> str:
        return self.meta["kind"]

    @property
    def title(self) -> str:
        return self.meta["title"]

    @property
    def points(self) -> float:
        return float(self.meta["points"])

    @property
    def prompt(self) -> str:
        return self.meta["prompt"]

    @property
    def hint(self) -> str:
        return self.meta["hint"]

    @property
    def choices(self) -> dict[str, str] | None:
        return self.meta.get("choices")

    @property
    def function(self) -> str | None:
        """The function the learner writes (bughunt and completion exercises)."""
        return self.meta.get("function")

    def visibility(self, check: str | None = None) -> str:
        """When a learner sees `check` (a property key such as "agrees_with_reference"; None:
        the exercise's default) on Gradescope: one of VISIBILITIES."""
        value = self.meta.get("visibility", DEFAULT_VISIBILITY)
        if isinstance(value, str):
            return value
        checks = value.get("checks") or {}
        if check is not None and check in checks:
            return checks[check]
        return value.get("default", DEFAULT_VISIBILITY)

    def visibility_checks(self) -> dict[str, str]:
        """The per-check visibilities the metadata names ({} when it names none)."""
        value = self.meta.get("visibility")
        return dict(value.get("checks") or {}) if isinstance(value, dict) else {}

    @property
    def grader(self) -> str | dict | None:
        """The module whose SUITE grades the function, or the agreement grader's spec (bughunt
        and completion exercises; graders.grading.suite_for reads it)."""
        return self.meta.get("grader")

    @property
    def stub(self) -> str | None:
        """The shipped file's `code_fingerprint`, when the metadata gives one."""
        return self.meta.get("stub")

    def fingerprint(self, source: str) -> str | None:
        """`code_fingerprint` of a file of this exercise, its written answer not counted."""
        return code_fingerprint(source, [self.reflection["variable"]] if self.reflection else [])

    @property
    def reflection(self) -> dict | None:
        """{"variable": NAME, "question": text}: a written answer, read and passed on, ungraded."""
        return self.meta.get("reflection")

    def relpath(self, root: Path | None = None) -> str:
        """The file's path relative to the repository root (as a learner types it)."""
        base = Path(root) if root is not None else self.root or ROOT
        try:
            return self.path.resolve().relative_to(base.resolve()).as_posix()
        except ValueError:
            return str(self.path)



DRAFTS = ("exercises", "drafts")   # the generator's records, one JSON file per drafted id
DRAFT_LIMIT = 2_000_000            # bytes: a record holds a few seeds' metrics, ~10 kB


def draft_record_path(root: Path, exercise_id: str) -> Path:
    """Where the generator keeps the record of the draft `exercise_id` (for the instructor)."""
    return Path(root).joinpath(*DRAFTS, f"{exercise_id}.json")


def read_draft_record(root: Path, exercise_id: str, file_name: str) -> dict | None:
    """The generator's record of the exercise file `file_name` (None when it has none).

    A record names the file it was written with: one left behind by a deleted draft does not
    describe another exercise that later took its id (MetadataError for a malformed one)."""
    import json
    path = draft_record_path(root, exercise_id)
    if not path.exists():
        return None
    try:
        record = json.loads(read_regular(path, DRAFT_LIMIT).decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise MetadataError(f"{path}: the generator's record of {exercise_id} cannot be read "
                            f"({err}); restore it from git or delete it") from None
    record = validate_draft(path, record)
    if record.get("exercise") != exercise_id or not isinstance(record.get("file"), str):
        raise MetadataError(f"{path}: a draft record needs 'exercise': {exercise_id!r} and "
                            "'file': the exercise file's name")
    return record if record["file"] == file_name else None


def read_exercise(path: Path, status: str, root: Path | None = None) -> Exercise:
    """The Exercise of one file (MetadataError if its metadata is missing or malformed)."""
    path = Path(path)
    match = FILE_PATTERN.match(path.name)
    if not match:
        raise MetadataError(f"{path}: exercise files are named exN_<lowercase_name>.py")
    found = read_literals(path, LITERALS)
    if "EXERCISE" not in found:
        raise MetadataError(f"{path}: no top-level EXERCISE = {{...}} metadata literal")
    meta, line = found["EXERCISE"]
    meta = validate(path, meta, line)
    if meta["id"] != match.group(1):
        raise MetadataError(f"{path}:{line}: EXERCISE['id'] is {meta['id']!r} but the file "
                            f"name says {match.group(1)!r}")
    base = Path(root) if root is not None else path.resolve().parents[2]
    draft = read_draft_record(base, meta["id"], path.name)
    if "DRAFT" in found:  # a record still inside the file (the gate and the release refuse it)
        inline = validate_draft(path, *found["DRAFT"])
        draft = draft if draft is not None else inline
    return Exercise(meta["id"], path, status, meta, found.get("PROMOTION", (None, 0))[0], base,
                    draft)


def exercise_files(root: Path | None = None) -> list[tuple[Path, str]]:
    """(path, status) of every file that looks like an exercise, in folder then name order."""
    base = Path(root) if root is not None else ROOT
    files = []
    for status in STATUSES:
        folder = base / "exercises" / status
        if folder.is_dir():
            files += [(p, status) for p in sorted(folder.glob("ex*.py"))
                      if FILE_PATTERN.match(p.name)]
    return files


def find_exercises(root: Path | None = None) -> list[Exercise]:
    """Every exercise under root/exercises/, ordered ex1, ex2, ...

    Raises MetadataError for a malformed file or an id found in both suggested/ and promoted/
    (or twice in one folder): grading the wrong copy silently would be worse."""
    by_id: dict[str, Exercise] = {}
    base = Path(root) if root is not None else ROOT
    for path, status in exercise_files(base):
        exercise = read_exercise(path, status, base)
        if exercise.id in by_id:
            other = by_id[exercise.id]
            raise MetadataError(
                f"{exercise.id} exists twice: {other.relpath(root)} and {exercise.relpath(root)};"
                " keep one (a promoted exercise leaves suggested/)")
        by_id[exercise.id] = exercise
    return sorted(by_id.values(), key=lambda e: e.number)


def get_exercise(exercise_id: str, root: Path | None = None) -> Exercise:
    """The exercise with this id ("ex3"; "3" and "EX3" are accepted too)."""
    wanted = str(exercise_id).strip().lower()
    if wanted.isdigit():
        wanted = f"ex{wanted}"
    exercises = find_exercises(root)
    for exercise in exercises:
        if exercise.id == wanted:
            return exercise
    valid = ", ".join(e.id for e in exercises) or "none (exercises/ is empty)"
    raise ExerciseNotFound(f"no exercise {exercise_id!r}; valid ids: {valid}")
