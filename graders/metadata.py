"""Exercise discovery and metadata, read from the files without running them.

Standard library only, no imports from `graders`: the page renderer loads this file on its own,
without torch (rewriting a literal also uses the stdlib-only `reference.atomic`). Each exercise
is one file `exercises/{suggested,promoted}/exN_<name>.py` holding a top-level literal

    EXERCISE = {"id": "exN", "title": ..., "kind": "predict" | "bughunt" | "completion",
                "points": ..., "prompt": <Markdown>, "hint": <Markdown>, ...}

(predict exercises add "choices" {"A": text, ...} and a salted answer hash; bughunt and
completion add "function", the name the learner writes, and "grader", the module whose SUITE
grades it (or {"kind": "agreement", ...}: graders/properties/agreement.py); any exercise may
add "effort" {"reading_minutes": N, "runs": N} for the page, and "visibility", when a learner
sees each check on Gradescope, see `VISIBILITIES`; a bug hunt may add "stub", the shipped
file's `code_fingerprint`, so that a file whose code is still that one is graded *not
attempted*, however many checks its bug lets pass, and "reference", the name of the
reference function the graded one stands for: what the generator reads to know which functions
the exercises already grade), and optionally `PROMOTION = None`, the promotion record a tool
rewrites with `set_literal`. A candidate written by the exercise generator
(graders/authoring/draft/) has its record beside it, for the instructor only:
`exercises/drafts/exN.json`, `{"exercise": ID, "file": its file name, "generator": VERSION,
"kind": "bughunt" | "predict", "mutation" | "knob": {...}, "measurements": {...},
"overlaps": [...]}`, what was changed and what qualified it
(it gives the answer away, so it is never in the exercise file, and the learner release leaves
the folder out). An exercise file may still hold such a record as a `DRAFT = {...}` literal (a
draft from before the record moved out); it is read the same way, and the promotion gate and
the release refuse it.
Literals are read with `ast.literal_eval`, so a learner's half-edited function below the metadata
never stops discovery: when the whole file does not parse, the assignment alone is parsed.
"""

from __future__ import annotations

import ast
import dataclasses
import errno
import hashlib
import io
import os
import pprint
import re
import stat
import tokenize
from collections.abc import Iterable
from pathlib import Path
from typing import Any

ROOT_ENV = "Z2R_ROOT"
# The folder this code sits in: a course checkout when run from one (or installed editable),
# site-packages when installed as a wheel.
CODE_ROOT = Path(__file__).resolve().parents[1]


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
KINDS = ("predict", "bughunt", "completion")
FILE_PATTERN = re.compile(r"^(ex[0-9]+)_[a-z0-9_]+\.py$")
MODULE_PATTERN = re.compile(r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)+$")
_REQUIRED = {"id": str, "title": str, "kind": str, "prompt": str, "hint": str}
# Every other key an EXERCISE literal may hold, and who reads it. A key outside this table is
# refused (a misspelt "hnit" or "time_limt_s" would otherwise be ignored without a word).
_OPTIONAL = {
    "points": "the exercise's points (required; checked below)",
    "version": "bumped when the exercise changes meaning: results and journals name it",
    "choices": "predict: {LETTER: text}",
    "answer_salt": "predict: the salt of answer_sha256",
    "answer_sha256": "predict: the salted digest of the intended letter",
    "explanation_sealed": "predict: the explanation, sealed until a run shows the outcome",
    "function": "bughunt/completion: the name the learner writes",
    "grader": "bughunt/completion: the module whose SUITE grades it, or an agreement grader",
    "reference": "bughunt/completion: the reference function the graded one stands for",
    "rubric": "bughunt/completion: the weighted items of understanding (properties/rubric.py)",
    "stub": "bughunt: the shipped file's fingerprint",
    "reflection": "the written answer: {variable, question, model_answer}",
    "effort": "the page's estimate: {reading_minutes, runs}",
    "visibility": "when Gradescope shows a check",
    "time_limit_s": "seconds one call of the learner's function may take (default: Limits.call_s)",
    "check_budget_s": "the promotion gate's CPU budget for one check (default: per kind)",
}
# Gradescope's visibility values (its autograder specification): when a learner sees a check.
# EXERCISE["visibility"] is one of them for every check of the exercise, or
# {"default": V, "checks": {CHECK_KEY: V, ...}}; absent, every check is "visible" (a learner
# can run the same checks locally with `pytest -k EX`, so hiding them rarely hides anything).
VISIBILITIES = ("visible", "after_due_date", "after_published", "hidden")
DEFAULT_VISIBILITY = "visible"
_MISSING = object()


class MetadataError(ValueError):
    """An exercise file whose metadata cannot be used (names the file and, when known, line)."""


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


LITERALS = ("EXERCISE", "PROMOTION", "DRAFT")   # the metadata a tool reads from an exercise file
FINGERPRINT = re.compile(r"[0-9a-f]{64}")


def code_fingerprint(source: str, answers: Iterable[str] = ()) -> str | None:
    """sha256 of a file's code as Python reads it: its syntax tree without docstrings and
    without the top-level assignments to the metadata literals (EXERCISE, PROMOTION, DRAFT)
    and to `answers` (the variable of a written answer), so that comments, layout, docstrings,
    metadata and answers do not count, and any other change does. None when the source does
    not parse."""
    skipped = {*LITERALS, *answers}
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None
    tree.body = [node for node in tree.body if assignment(node)[0] not in skipped]
    try:
        for node in list(ast.walk(tree)):
            body = getattr(node, "body", None)
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                    and body and isinstance(body[0], ast.Expr) \
                    and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
        text = ast.dump(tree, include_attributes=False)
    except RecursionError:
        return None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


SOURCE_LIMIT = 1_000_000    # bytes: the most of one file the harness reads (an exercise is ~20 kB)


class RefusedFile(OSError):
    """A file the harness does not read: a symbolic link (on the way or at the end), not a
    regular file (a FIFO, a device, a folder), larger than the limit, or unreadable. Its text
    says why, without the path (the caller names the file as its reader knows it)."""


def read_regular(path: str | os.PathLike, limit: int = SOURCE_LIMIT, *,
                 base: str | os.PathLike | None = None) -> bytes:
    """The bytes of a regular file, read once, at most `limit` of them, never blocking and
    never through a symbolic link: the one way the trusted side reads a file a submission
    (or any author) controls. With `base`, `path` is relative to it and every folder on the
    way is opened without following a link too, so swapping one for a link between a check
    and this read changes nothing. Raises RefusedFile."""
    flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    parts = Path(path).parts if base is not None else ()
    if base is not None and (not parts or Path(path).is_absolute() or ".." in parts):
        raise RefusedFile(f"{path} is not a path inside its folder")
    folder = None
    try:
        if base is not None:
            folder = os.open(base, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
            for i, part in enumerate(parts[:-1]):
                try:
                    inner = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW
                                    | os.O_CLOEXEC, dir_fd=folder)
                except OSError as err:
                    shown = "/".join(parts[:i + 1])
                    if err.errno in (errno.ELOOP, errno.ENOTDIR) and os.path.islink(
                            os.path.join(base, *parts[:i + 1])):
                        raise RefusedFile(f"{shown} is a symbolic link; submit the files "
                                          "themselves") from None
                    raise RefusedFile(f"{shown} cannot be opened ({err.strerror})") from None
                os.close(folder)
                folder = inner
        try:
            fd = os.open(parts[-1] if base is not None else path, flags, dir_fd=folder)
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise RefusedFile("is a symbolic link; submit the file itself") from None
            raise RefusedFile(f"cannot be read ({err.strerror})") from None
    finally:
        if folder is not None:
            os.close(folder)
    try:
        info = os.fstat(fd)  # the opened file itself, whatever the name points at by now
        if not stat.S_ISREG(info.st_mode):
            raise RefusedFile("is not a regular file")
        if info.st_size > limit:
            raise RefusedFile(f"is {info.st_size:,} bytes (more than the {limit:,} allowed)")
        chunks, total = [], 0
        while True:  # a file that grows while it is read stops at limit + 1 bytes
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise RefusedFile(f"grew past the {limit:,} bytes allowed while it was read")
        return b"".join(chunks)
    except OSError as err:
        if isinstance(err, RefusedFile):
            raise
        raise RefusedFile(f"cannot be read ({err.strerror})") from None
    finally:
        os.close(fd)


def decode_source(data: bytes, where: str = "<source>") -> str:
    """A file's bytes as Python decodes a source file (a BOM or a coding line is honoured);
    MetadataError when they are not text."""
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
        return data.decode(encoding)
    except (UnicodeDecodeError, SyntaxError, LookupError) as err:
        raise MetadataError(f"{where}: cannot be read ({err})") from err


def read_literals(path: Path, names: Iterable[str]) -> dict[str, tuple[Any, int]]:
    """{name: (value, line)} for each top-level `name = <literal>` found in the file.

    Never runs the file. A name assigned a non-literal raises MetadataError; a name that is
    absent is simply not in the result. The file is read once, through `read_regular`."""
    try:
        data = read_regular(path)
    except RefusedFile as err:
        raise MetadataError(f"{path}: {err}") from err
    return literals_in(data, names, str(path))


def literals_in(data: bytes, names: Iterable[str], where: str = "<source>"
                ) -> dict[str, tuple[Any, int]]:
    """`read_literals` on a file's bytes already read: one parse of the whole file and, when
    it does not parse, work linear in its size to find each assignment on its own."""
    wanted = list(names)
    source = decode_source(data, where)
    try:
        tree = ast.parse(data, filename=where)
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        return {name: found for name in wanted
                if (found := _literal_from_fragment(where, source, name)) is not None}
    found: dict[str, tuple[Any, int]] = {}
    for node in tree.body:
        target, value = assignment(node)
        if target in wanted:
            found[target] = (_evaluate(where, target, value), node.lineno)
    return found


def assignment(node: ast.stmt) -> tuple[str | None, ast.expr | None]:
    """(name, value) of a top-level `NAME = value` or `NAME: T = value`, else (None, None)."""
    if isinstance(node, ast.Assign) and len(node.targets) == 1 \
            and isinstance(node.targets[0], ast.Name):
        return node.targets[0].id, node.value
    if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value:
        return node.target.id, node.value
    return None, None


def _evaluate(path: str | Path, name: str, value: ast.expr) -> Any:
    try:
        return ast.literal_eval(value)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as err:
        raise MetadataError(f"{path}:{value.lineno}: {name} must be a plain literal (strings, "
                            f"numbers, dicts, lists), read without running the file ({err})"
                            ) from err


def _literal_from_fragment(where: str, source: str, name: str) -> tuple[Any, int] | None:
    """The file has a syntax error somewhere: parse `name = ...` on its own. From each line
    that starts such an assignment, the tokenizer finds where the statement ends (it tracks
    brackets and strings), and that fragment alone is parsed, once. A start line inside an
    earlier candidate's statement belongs to it and is not tried again, so however the file
    is broken (an unclosed `(` runs to its end) the work stays linear in its size: growing a
    fragment line by line and re-parsing it each time took hours on a 180 kB file."""
    lines = io.StringIO(source, newline=None).readlines()
    start = re.compile(rf"^{re.escape(name)}\s*(:[^=]*)?=")
    covered = 0          # lines [0, covered) belong to a candidate already tried
    for i, line in enumerate(lines):
        if i < covered or not start.match(line):
            continue
        end = _statement_end(lines, i)
        covered = end if end is not None else len(lines)
        if end is None:  # unclosed to the end of the file: nothing after it can be read
            return None
        try:
            tree = ast.parse("".join(lines[i:end]))
        except (SyntaxError, ValueError, MemoryError, RecursionError):
            continue
        target, value = assignment(tree.body[0]) if len(tree.body) == 1 else (None, None)
        if target == name:
            return _evaluate(where, name, value), i + 1
    return None


def _statement_end(lines: list[str], first: int) -> int | None:
    """The index after the last line of the statement that starts at `lines[first]`, or None
    when it never ends (a bracket or a string left open to the end of the file)."""
    rest = iter(lines[first:])
    try:
        for token in tokenize.generate_tokens(lambda: next(rest, "")):
            if token.type in (tokenize.NEWLINE, tokenize.ENDMARKER):
                return first + token.end[0]
    except (tokenize.TokenError, SyntaxError):
        return None
    return None


def read_literal(path: Path, name: str, default: Any = None) -> Any:
    """One top-level literal of a file (default when absent)."""
    found = read_literals(path, [name])
    return found[name][0] if name in found else default


def validate(path: Path, meta: Any, line: int = 1) -> dict:
    """Check an EXERCISE literal; return it, or raise MetadataError saying what to fix."""
    where = f"{path}:{line}"
    if not isinstance(meta, dict):
        raise MetadataError(f"{where}: EXERCISE must be a dict, not {type(meta).__name__}")
    problems = [*_key_problems(meta), *_kind_problems(meta), *_option_problems(meta),
                *_visibility_problems(meta.get("visibility", DEFAULT_VISIBILITY))]
    if problems:
        raise MetadataError(f"{where}: EXERCISE: " + "; ".join(problems))
    return meta


def _key_problems(meta: dict) -> list[str]:
    """Unknown keys, missing ones, and the numbers every exercise has."""
    problems = []
    for key in meta:
        if key not in _REQUIRED and key not in _OPTIONAL:
            import difflib
            near = difflib.get_close_matches(str(key), [*_REQUIRED, *_OPTIONAL], n=1)
            problems.append(f"unknown key {key!r}" + (f" (did you mean {near[0]!r}?)"
                                                       if near else ""))
    for key in ("time_limit_s", "check_budget_s"):
        value = meta.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not 0 < value <= 3600):
            problems.append(f"{key!r} must be a number of seconds in (0, 3600], not {value!r}")
    version = meta.get("version")
    if version is not None and (isinstance(version, bool) or not isinstance(version, int)
                                or version < 1):
        problems.append(f"'version' must be a whole number >= 1, not {version!r}")
    for key, kind in _REQUIRED.items():
        if key not in meta:
            problems.append(f"missing {key!r}")
        elif not isinstance(meta[key], kind) or (kind is str and key != "hint"
                                                 and not meta[key].strip()):
            problems.append(f"{key!r} must be a non-empty {kind.__name__}")
    points = meta.get("points", _MISSING)
    if points is _MISSING:
        problems.append("missing 'points'")
    elif isinstance(points, bool) or not isinstance(points, (int, float)) or not points > 0:
        problems.append(f"'points' must be a positive number, not {points!r}")
    return problems


def _kind_problems(meta: dict) -> list[str]:
    """What the exercise's kind asks for: choices, or a function and its grader."""
    problems = []
    kind = meta.get("kind")
    if isinstance(kind, str) and kind not in KINDS:
        problems.append(f"'kind' must be one of {', '.join(KINDS)}, not {kind!r}")
    if kind == "predict":
        choices = meta.get("choices")
        if not isinstance(choices, dict) or len(choices) < 2 or not all(
                isinstance(k, str) and isinstance(v, str) and v.strip()
                for k, v in choices.items()):
            problems.append("a predict exercise needs 'choices': {\"A\": text, \"B\": text, ...}")
    elif kind in ("bughunt", "completion"):
        function = meta.get("function")
        if not isinstance(function, str) or not function.isidentifier():
            problems.append(f"a {kind} exercise needs 'function': the name the learner writes")
        grader = meta.get("grader")
        agreement = isinstance(grader, dict) and grader.get("kind") == "agreement" and all(
            isinstance(grader.get(k), str) and grader[k].isidentifier()
            for k in ("reference", "region"))
        if not agreement and not (isinstance(grader, str) and MODULE_PATTERN.match(grader)):
            problems.append(f"a {kind} exercise needs 'grader': the module whose SUITE grades "
                            "it, e.g. \"graders.properties.forward_noise\", or {\"kind\": "
                            "\"agreement\", \"reference\": NAME, \"region\": REGION}")
    reference = meta.get("reference")
    if reference is not None and not (kind in ("bughunt", "completion")
                                      and isinstance(reference, str) and reference.isidentifier()):
        problems.append("'reference' is for a bughunt or completion exercise: the name of the "
                        "reference function the graded one stands for, e.g. \"q_sample\"")
    stub = meta.get("stub")
    if stub is not None and not (kind == "bughunt" and isinstance(stub, str)
                                 and FINGERPRINT.fullmatch(stub)):
        problems.append("'stub' is for a bughunt exercise: the shipped file's fingerprint, "
                        "64 hex digits (graders.metadata.code_fingerprint)")
    return problems


def _option_problems(meta: dict) -> list[str]:
    """The optional structured keys: effort and reflection."""
    problems = []
    effort = meta.get("effort")
    if effort is not None and not (
            isinstance(effort, dict) and set(effort) <= {"reading_minutes", "runs"}
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0
                    for v in effort.values())):
        problems.append("'effort' must be {\"reading_minutes\": N, \"runs\": N} (numbers >= 0)")
    reflection = meta.get("reflection")
    if reflection is not None and not (
            isinstance(reflection, dict) and isinstance(reflection.get("variable"), str)
            and reflection["variable"].isidentifier()
            and isinstance(reflection.get("question"), str)):
        problems.append("'reflection' must be {\"variable\": NAME, \"question\": text}")
    return problems


def _visibility_problems(value: Any) -> list[str]:
    allowed = ", ".join(repr(v) for v in VISIBILITIES)
    shape = ("'visibility' must be one of " + allowed + ", or {\"default\": V, \"checks\": "
             "{CHECK_KEY: V}}")
    if isinstance(value, str):
        return [] if value in VISIBILITIES else [f"{shape}; not {value!r}"]
    if not isinstance(value, dict) or not set(value) <= {"default", "checks"}:
        return [f"{shape}; not {value!r}"]
    problems = []
    if "default" in value and value["default"] not in VISIBILITIES:
        problems.append(f"'visibility' default must be one of {allowed}, not "
                        f"{value['default']!r}")
    checks = value.get("checks", {})
    if not isinstance(checks, dict):
        problems.append(f"'visibility' checks must be a dict {{CHECK_KEY: V}}, not {checks!r}")
    else:
        for key, seen in checks.items():
            if not isinstance(key, str) or not key.isidentifier():
                problems.append(f"'visibility' checks: {key!r} is not a check key (such as "
                                "'agrees_with_reference')")
            elif seen not in VISIBILITIES:
                problems.append(f"'visibility' of check {key!r} must be one of {allowed}, not "
                                f"{seen!r}")
    return problems


def validate_draft(path: Path, draft: Any, line: int = 1) -> dict:
    """Check a DRAFT literal; return it, or raise MetadataError saying what to fix."""
    where = f"{path}:{line}: DRAFT"
    if not isinstance(draft, dict):
        raise MetadataError(f"{where} must be a dict, not {type(draft).__name__}")
    problems = []
    if not isinstance(draft.get("generator"), str) or not draft["generator"].strip():
        problems.append("'generator' must name the generator and its version")
    what = {"bughunt": "mutation", "predict": "knob"}.get(draft.get("kind"))
    if what is None:
        problems.append(f"'kind' must be 'bughunt' or 'predict', not {draft.get('kind')!r}")
    elif not isinstance(draft.get(what), dict):
        problems.append(f"a {draft['kind']} draft needs {what!r}: a dict saying what was changed")
    if not isinstance(draft.get("measurements"), dict) or not draft["measurements"]:
        problems.append("'measurements' must be a non-empty dict: what qualified the draft")
    if problems:
        raise MetadataError(f"{where}: " + "; ".join(problems))
    return draft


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


def set_literal(path: Path, name: str, value: Any) -> None:
    """Rewrite the top-level `name = <literal>` of a file (appending it when absent), keeping
    every other line as it is, atomically (reference/atomic.py)."""
    path = Path(path)
    text = pprint.pformat(value, width=96, sort_dicts=False)
    if ast.literal_eval(text) != value:
        raise MetadataError(f"{name}: {value!r} is not representable as a literal")
    source = path.read_text(encoding="utf-8")
    try:
        tree = ast.parse(source, filename=str(path))
    except SyntaxError as err:
        raise MetadataError(f"{path}:{err.lineno}: cannot rewrite {name}: the file does not "
                            f"parse ({err.msg})") from err
    lines = source.splitlines(keepends=True)
    new = f"{name} = {text}\n".splitlines(keepends=True)
    for node in tree.body:
        if assignment(node)[0] == name:
            lines[node.lineno - 1:node.end_lineno] = new
            break
    else:
        if lines and not lines[-1].endswith("\n"):
            lines[-1] += "\n"
        lines += ["\n", *new]
    from reference.atomic import write_text_atomic  # here: reading needs nothing but stdlib
    write_text_atomic(path, "".join(lines))
