"""The learner release: what a course hands to its learners (`python -m graders release --out DIR`).

The release is the course checkout's tracked files less what would give an answer away or is
the instructor's alone:

- `exercises/solutions/` (each exercise's solution and stored variants), `exercises/drafts/`
  (the generator's record of each draft: the mutation or the knob's measured direction, hence
  the answer), every generator candidate not yet promoted (nobody has reviewed it; a promoted
  one is handed out like any exercise, its record staying behind), the project's own `tests/`
  (they grade the solutions and name the intended letters), `bench/` and `.ci/`, and the
  course grading key file (`.z2r-grading-key`, git-ignored anyway);
- in each predict-then-run file, the answer key (`answer_salt`, `answer_sha256`) and the sealed
  explanation (three letters to hash would recover either), and `CLAIMS` with the functions only
  it names (it is keyed by the intended letter). Its predicates stay: they say which choice a
  measurement supports, so the learner's check computes the outcome from the run itself.

The stubs, the reference, the chapter and its page sources, and the grading runtime
(`graders/`, `conftest.py`, `pyproject.toml`) are copied as they are, so `pytest -k EX`,
`check`, `hint`, `run` and `python -m site_render build` work in the release as in the course
checkout. Before the release is renamed into place, every file in it is searched for what must
not be there (each stored variant's code, the key file, the digests and sealed texts, every
draft record's text and the change it names, a DRAFT literal left in an exercise file); a hit
refuses the release. The folder is staged beside DIR and renamed into place whole.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from graders.metadata import DRAFTS, FILE_PATTERN, ROOT, MetadataError
from graders.metadata.files import literals_in
from graders.profiles import KEY_FILE

# Top-level folders and files a learner never gets (see the module docstring for why).
LEFT_OUT_TOP = {"tests", "bench", ".ci", KEY_FILE}
LEFT_OUT_UNDER = ("exercises/solutions/", "/".join(DRAFTS) + "/")
KEY_FIELDS = ("answer_salt", "answer_sha256", "explanation_sealed")
NOTE_NAME = "RELEASE.md"
# the docstring's paragraph on hashed answers, which a release no longer holds
SPOILER_PARAGRAPH = re.compile(r'(?<=\n)Spoilers, honestly:.*?(?=\n\n|\n""")', re.S)
RELEASE_SPOILERS = (
    "This is the learner release: it holds no answer key and no sealed explanation. The\n"
    "check decides the outcome from your run, with the predicates below; the chapter page\n"
    "explains it, in the folds after the question. Predict first: the point is to find out\n"
    "whether your intuition holds.")

NOTE = """# The learner release

Written by `python -m graders release` from the course checkout{commit}. It holds the
exercise stubs, the reference program, the chapter and its page sources and the grading
runtime; it holds no solutions, no stored variants, no unreviewed drafts or draft records, no
answer keys and no sealed explanations (the course's own tests, benchmarks and grading key stay
with the instructor too).

The commands are the course checkout's (README.md, "For learners"): `python -m graders status`,
`predict`, `check`, `hint`, `run`, `pytest -k ex3`, `python -m site_render build`. A
predict-then-run check decides the outcome from your own run, by the exercise's predicates.

Hand in with `python -m graders submit` (a zip of your exercise files, your prediction records
and your runs' metrics), or commit your work: your prediction records live in `predictions/`,
which is committed with it.
"""


class ReleaseError(Exception):
    """A release that cannot or must not be written (exit 2)."""


# ---- what goes in ------------------------------------------------------------------------------
def _tracked(root: Path) -> list[str]:
    from graders.authoring.bundle import AutograderError, tracked_files
    try:
        return tracked_files(root)
    except AutograderError as err:
        raise ReleaseError(str(err).replace("bundle", "release")) from None


def left_out(rel: str) -> bool:
    """Whether the tracked file `rel` (a POSIX path) stays out of every release."""
    return rel.split("/", 1)[0] in LEFT_OUT_TOP or rel.startswith(LEFT_OUT_UNDER)


def is_exercise_file(rel: str) -> bool:
    parts = rel.split("/")
    return len(parts) == 3 and parts[0] == "exercises" and parts[1] in ("suggested", "promoted") \
        and parts[2].endswith(".py")


def _literals(data: bytes, rel: str) -> dict:
    try:
        return {name: value for name, (value, _) in
                literals_in(data, ("EXERCISE", "DRAFT"), rel).items()}
    except (MetadataError, SyntaxError, ValueError) as err:
        raise ReleaseError(f"{rel}: cannot read its metadata ({err}); fix it first") from None


def strip_answers(source: str, rel: str = "<exercise>") -> str:
    """A predict-then-run file without its answer key, sealed explanation and CLAIMS (and the
    functions and comment block only CLAIMS uses); every other line as it was."""
    tree = ast.parse(source, filename=rel)
    lines = source.splitlines(keepends=True)
    drop: set[int] = set()            # 0-based line numbers
    predicates: set[str] = set()
    claimed: set[str] = set()
    for node in tree.body:
        target = node.targets[0].id if isinstance(node, ast.Assign) and len(node.targets) == 1 \
            and isinstance(node.targets[0], ast.Name) else None
        if target == "EXERCISE" and isinstance(node.value, ast.Dict):
            keys = node.value.keys
            for i, (key, value) in enumerate(zip(keys, node.value.values, strict=True)):
                if not (isinstance(key, ast.Constant) and key.value in KEY_FIELDS):
                    continue
                # an entry runs to the line before the next key (its closing parenthesis and
                # comma are not part of the value's node), the last one to the line before `}`
                following = keys[i + 1] if i + 1 < len(keys) else None
                end = following.lineno - 1 if following is not None else node.value.end_lineno - 1
                if end < value.end_lineno or (following is not None
                                              and following.lineno == key.lineno):
                    raise ReleaseError(f"{rel}: EXERCISE[{key.value!r}] shares a line with "
                                       "another entry; give each key entry lines of its own")
                drop.update(range(key.lineno - 1, end))
        elif target == "PREDICATES" and isinstance(node.value, ast.Dict):
            predicates.update(v.id for v in node.value.values if isinstance(v, ast.Name))
        elif target == "CLAIMS":
            drop.update(_with_comments(lines, node))
            if isinstance(node.value, ast.Dict):
                claimed.update(e.id for v in node.value.values if isinstance(v, ast.List)
                               for e in v.elts if isinstance(e, ast.Name))
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in claimed - predicates:
            drop.update(_with_comments(lines, node))
    kept = "".join(line for i, line in enumerate(lines) if i not in drop)
    kept = re.sub(r"\n{4,}", "\n\n\n", kept)      # no gap wider than two blank lines
    kept = SPOILER_PARAGRAPH.sub(lambda _: RELEASE_SPOILERS, kept, count=1)
    ast.parse(kept, filename=rel)  # a stripped file that no longer parses is our bug: loud
    return kept


def _with_comments(lines: list[str], node: ast.stmt) -> range:
    """The statement's lines with the comment block right above it (0-based)."""
    first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])]) - 1
    while first > 0 and lines[first - 1].lstrip().startswith("#"):
        first -= 1
    return range(first, node.end_lineno)


def release_content(root: Path) -> dict[str, bytes]:
    """{relative path: bytes} of the release written from the checkout `root`."""
    content: dict[str, bytes] = {}
    for rel in _tracked(root):
        if left_out(rel):
            continue
        data = (root / rel).read_bytes()
        if is_exercise_file(rel):
            found = _literals(data, rel)
            if rel.split("/")[1] == "suggested" and _is_draft(root, rel, found):
                continue  # a generator's candidate nobody has reviewed yet
            meta = found.get("EXERCISE")
            if isinstance(meta, dict) and meta.get("kind") == "predict":
                data = strip_answers(data.decode("utf-8"), rel).encode("utf-8")
        content[rel] = data
    return content


def _is_draft(root: Path, rel: str, found: dict) -> bool:
    """Whether the exercise file `rel` is a generator's candidate: it has a draft record (or,
    from before records moved out, a DRAFT literal)."""
    from graders.metadata import read_draft_record
    if found.get("DRAFT") is not None:
        return True
    name = rel.rsplit("/", 1)[-1]
    match = FILE_PATTERN.match(name)
    try:
        return match is not None and read_draft_record(root, match.group(1), name) is not None
    except MetadataError as err:
        raise ReleaseError(f"{err}") from None


def draft_secrets(root: Path) -> dict[str, str]:
    """{text: what it is} of every draft record in exercises/drafts/: the record whole and the
    change it names (a bug hunt's `before` -> `after`, a knob's measured direction), which
    appear nowhere a learner should read them."""
    import json
    found: dict[str, str] = {}
    folder = root.joinpath(*DRAFTS)
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        rel = path.relative_to(root).as_posix()
        text = path.read_text(encoding="utf-8", errors="replace")
        found[text.strip()] = f"the draft record {rel}"
        try:
            record = json.loads(text)
        except ValueError:
            continue
        mutation = record.get("mutation") if isinstance(record, dict) else None
        if isinstance(mutation, dict) and mutation.get("before") and mutation.get("after"):
            found[f"`{mutation['before']}` -> `{mutation['after']}`"] = \
                f"the change {rel} records (it names the fix)"
        measured = record.get("measurements") if isinstance(record, dict) else None
        if isinstance(measured, dict) and isinstance(measured.get("summary"), str):
            found[measured["summary"]] = f"the measured outcome {rel} records (the answer)"
    return {k: v for k, v in found.items() if k}


# ---- what must not be in it ----------------------------------------------------------------------
def secrets_of(root: Path) -> dict[str, str]:
    """{text that must appear in no release file: what it is}: the answer digests, the sealed
    explanations (whole, line by line and unsealed), the grading key, and the code of every
    function of the stored solutions and variants that is not also in a learner's stub."""
    from graders.metadata import find_exercises
    from graders.predict.keys import unseal
    found: dict[str, str] = {}
    stubs: set[str] = set()
    for exercise in find_exercises(root):
        source = exercise.path.read_text(encoding="utf-8")
        stubs.update(_function_dumps(source))
        meta = exercise.meta
        if not all(k in meta for k in KEY_FIELDS):
            continue
        found[meta["answer_sha256"]] = f"{exercise.id}'s answer digest"
        blob = meta["explanation_sealed"]
        found[blob] = f"{exercise.id}'s sealed explanation"
        for piece in re.findall(r'"([A-Za-z0-9+/=]{24,})"', source):
            if piece in blob:
                found[piece] = f"a line of {exercise.id}'s sealed explanation"
        for choice in exercise.choices or {}:
            text = unseal(blob, exercise.id, meta["answer_salt"], choice)
            if text:
                found[text.strip()] = f"{exercise.id}'s explanation, unsealed"
    found.update(draft_secrets(root))
    key = root / KEY_FILE
    if key.is_file():
        found[key.read_text(encoding="ascii", errors="replace").strip()] = KEY_FILE
    for path in sorted((root / "exercises" / "solutions").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        source = path.read_text(encoding="utf-8")
        for text, dump in _function_segments(source):
            if dump not in stubs:
                found[text] = f"a function of {rel}"
    return {k: v for k, v in found.items() if k}


def _function_segments(source: str) -> list[tuple[str, str]]:
    """(source text, AST dump without docstrings) of every top-level function."""
    try:
        tree = ast.parse(source)
    except SyntaxError:  # a variant that is broken on purpose: its text as a whole
        return [(source.strip(), source.strip())]
    out = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            out.append((ast.get_source_segment(source, node) or "", _dump(node)))
    return out


def _function_dumps(source: str) -> set[str]:
    return {dump for _, dump in _function_segments(source)}


def _dump(node: ast.AST) -> str:
    """The function's code as a structure: a reformatted or re-documented copy dumps alike."""
    node = ast.parse(ast.unparse(node)).body[0]
    body = getattr(node, "body", [])
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        node.body = body[1:] or [ast.Pass()]  # type: ignore[attr-defined]
    return ast.dump(node, annotate_fields=False)


def leaks(content: dict[str, bytes], secrets: dict[str, str], root: Path) -> list[str]:
    """What of `secrets` (or of a variant's code, by structure) the release content holds."""
    variant_dumps = {}
    for path in sorted((root / "exercises" / "solutions").rglob("*.py")):
        for _, dump in _function_segments(path.read_text(encoding="utf-8")):
            variant_dumps.setdefault(dump, path.relative_to(root).as_posix())
    stubs = set()
    for rel, data in content.items():
        if is_exercise_file(rel):
            stubs |= _function_dumps(data.decode("utf-8", "replace"))
    problems = []
    for rel, data in sorted(content.items()):
        text = data.decode("utf-8", "replace")
        if rel.startswith(LEFT_OUT_UNDER):
            problems.append(f"{rel} is the instructor's (solutions and draft records stay out)")
        problems += [f"{rel} holds {what}" for secret, what in secrets.items() if secret in text]
        if rel.endswith(".py"):
            for _, dump in _function_segments(text):
                if dump in variant_dumps and dump not in stubs:
                    problems.append(f"{rel} holds the code of {variant_dumps[dump]}")
        if is_exercise_file(rel):
            found = _literals(data, rel)
            meta = found.get("EXERCISE") or {}
            problems += [f"{rel} still has EXERCISE[{k!r}]" for k in KEY_FIELDS if k in meta]
            if found.get("DRAFT") is not None:
                problems.append(f"{rel} holds a DRAFT literal (the generator's record: it names "
                                "the fix); move it to exercises/drafts/ as the generator "
                                "writes it, and delete it from the file")
            if re.search(r"^CLAIMS\s*=", text, re.M):
                problems.append(f"{rel} still has CLAIMS (keyed by the intended letter)")
    return problems


# ---- writing it --------------------------------------------------------------------------------
def _commit_of(root: Path) -> str:
    done = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, timeout=60)
    return done.stdout.strip() if done.returncode == 0 else ""


def write_release(out: Path, root: Path = ROOT, *, git: bool = False) -> list[str]:
    """Write the release into `out` (absent or an empty folder), atomically; its files."""
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ReleaseError(f"--out {out}: not a folder; name a new or empty one")
    if out.is_dir() and any(out.iterdir()):
        raise ReleaseError(f"--out {out} is not empty; name a new or empty folder (nothing "
                           "was written)")
    resolved_root = root.resolve()
    if out.resolve() == resolved_root or resolved_root in out.resolve().parents:
        raise ReleaseError(f"--out {out} is inside the course checkout; write the release "
                           "elsewhere (its files would be the checkout's next time)")
    content = release_content(root)
    commit = _commit_of(root)
    content[NOTE_NAME] = NOTE.format(commit=f" (commit {commit})" if commit else "").encode()
    problems = leaks(content, secrets_of(root), root)
    if problems:
        raise ReleaseError("the release would give answers away, so it was not written:\n  "
                           + "\n  ".join(problems))
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.release-", dir=out.parent))
    try:
        for rel, data in content.items():
            target = stage / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
            source = root / rel
            if source.is_file():
                shutil.copymode(source, target)
        os.chmod(stage, 0o755)
        if git:
            _git_init(stage)
        os.rename(stage, out)   # onto an absent or empty folder: all or nothing
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return sorted(content)


def _git_init(folder: Path) -> None:
    """One commit of the whole release, so a course can push it as the learners' repository."""
    ident = ["-c", "user.name=z2r release", "-c", "user.email=release@localhost",
             "-c", "commit.gpgsign=false"]
    for argv in (["init", "-q"], ["add", "-A"],
                 ["commit", "-q", "-m", "The learner release (python -m graders release)"]):
        done = subprocess.run(["git", *ident, "-C", str(folder), *argv], capture_output=True,
                              text=True, timeout=120)
        if done.returncode != 0:
            raise ReleaseError(f"git {argv[0]} failed in the release: "
                               f"{(done.stderr or done.stdout).strip()}")


def release_command(args: argparse.Namespace) -> int:
    """`python -m graders release --out DIR [--git]`: 0 written, 2 refused."""
    from graders.commands import CliError
    root = Path(args.root or ROOT)
    try:
        files = write_release(Path(args.out), root, git=args.git)
    except ReleaseError as err:
        raise CliError(str(err)) from None
    except OSError as err:
        raise CliError(f"release stopped ({err}); nothing was written to {args.out}") from None
    print(f"wrote the learner release into {args.out}: {len(files)} files"
          + (", one git commit" if args.git else "")
          + f"; left out: {', '.join(sorted(LEFT_OUT_TOP))}, {', '.join(LEFT_OUT_UNDER)}, "
            "drafts not yet promoted, answer keys and sealed explanations")
    return 0
