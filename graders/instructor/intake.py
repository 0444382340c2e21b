"""What one submission folder holds, read without running any of it: the one intake of
`grade-dir` (batch.py) and of the Gradescope runner (autograder_run.py), so a folder gets the
same grade from both.

The shapes read: the files dropped flat (code files and `EX.json` records side by side), a
checkout, a checkout wrapped in one folder (a zip or a clone of it: `submission_folder`), and
the zip `python -m graders submit` writes, which is a checkout's layout. A submission may hold
the code exercise files (`ex3_bughunt_forward_noise.py`, ...: at its top, under
`exercises/{promoted,suggested}/`, or once anywhere a few folders down), the records of the
predict-then-run exercises (RECORD_PLACES: `predictions/EX.json`, committed with the learner's
work, else the older `.z2r/predictions/EX.json`, else `EX.json` flat), with
`outputs/exercises/` when the learner kept the runs, and `hints/EX.json` (or the older
`.z2r/hints/EX.json`), the feedback-ladder step reached. A record is judged on the grader's
own runs of its exercise's configuration (graders/predict/rerun.py); the metrics handed in are
compared with them.
Nothing is followed through a symbolic link (a linked folder would grade a classmate's file
as this learner's), and a file that is not what it should be (a folder, a FIFO, too large,
not JSON) is a verdict naming it.

Every file of a submission is read once, here, through `graders.metadata.files.read_regular` (no
link followed on the way, never blocking on a FIFO, its size capped), and everything else is
derived from those bytes: a code file is graded from a private snapshot of them (its written
answer, its fingerprint and the evaluator's copy all come from that snapshot), a record or a
hint step is read from a private copy. So a file swapped after intake, for a FIFO, a link to a
classmate's file or a bigger file, changes nothing of what is graded.
"""

from __future__ import annotations

import itertools
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from graders.evaluator.process import FILE_LIMIT
from graders.evaluator.text import escaped
from graders.metadata import FILE_PATTERN, Exercise
from graders.metadata.files import RefusedFile, read_regular
from graders.results import ExerciseResult, no_score

SEARCH_DEPTH = 4              # folders below a submission searched for a misplaced file
# folders whose files are never the learner's own copy of an exercise
TOOLS = {".git", ".z2r", "__MACOSX", ".ipynb_checkpoints", "__pycache__"}
METRICS_LIMIT = 5_000_000     # bytes: one metrics.json kept for the hash comparison
WALK_LIMIT = 100_000          # files looked at when searching a submission for a misplaced one


# Where a record may lie, in the order looked at: committed with the checkout (and in the
# `submit` zip), the older git-ignored place, and flat beside the code files (a drag and drop
# upload of `predictions/ex1.json` leaves it at the top)
RECORD_PLACES = (("predictions",), (".z2r", "predictions"), ())
RECORD_NAME = re.compile(r"ex\d+\.json")


def is_submission(folder: Path) -> bool:
    """True when `folder` is itself one learner's submission: it holds an exercise file
    (exN_*.py), an `exercises/` folder, a `.z2r/` record folder, a `predictions/` folder of
    records (exN.json) or a record uploaded flat (exN.json) directly."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return False
    return any((p.name in ("exercises", ".z2r") and p.is_dir() and not p.is_symlink())
               or (p.name == "predictions" and _holds_records(p))
               or (RECORD_NAME.fullmatch(p.name) is not None and not p.is_dir())
               or (FILE_PATTERN.match(p.name) is not None) for p in entries)


def submission_folder(submission: Path) -> Path:
    """The folder of `submission` that holds the learner's files: itself, or the one folder
    it holds when that is a submission and it is not (a checkout zipped in its folder, a
    repository cloned into one). Hidden entries and a zip tool's `__MACOSX` do not count."""
    if not submission.is_dir() or is_submission(submission):
        return submission
    try:
        entries = [p for p in submission.iterdir()
                   if not p.name.startswith(".") and p.name != "__MACOSX"]
    except OSError:
        return submission
    folders = [p for p in entries if p.is_dir() and not p.is_symlink()]
    if len(folders) == 1 and is_submission(folders[0]):
        return folders[0]
    return submission


def _holds_records(folder: Path) -> bool:
    """A `predictions/` folder of records, not a learner's folder that happens to be called
    so in a class folder (which holds exercise files, not exN.json)."""
    if folder.is_symlink() or not folder.is_dir():
        return False
    try:
        return any(RECORD_NAME.fullmatch(p.name) for p in itertools.islice(folder.iterdir(), 100))
    except OSError:
        return False


def intake(folder: Path, exercise: Exercise, snapshots: Path
           ) -> ExerciseResult | tuple[str, str, int, str]:
    """A predict exercise's verdict from its record, a code exercise's verdict when its file
    is missing or refused, else the code job (exercise id, the path of its snapshot, hint
    step, path as shown). The snapshot, the file's bytes as read now, is written into a new
    private folder under `snapshots` (which the caller removes when grading is over); it is
    what is graded. A submission wrapped in one folder is read inside it (submission_folder);
    paths are shown from `folder`."""
    inner = submission_folder(folder)
    if exercise.kind == "predict":
        result = grade_record(inner, exercise)
        if inner != folder and result.extra_data.get("file"):  # shown from the upload's top
            result.extra_data["file"] = f"{inner.relative_to(folder).as_posix()}/" \
                                        f"{result.extra_data['file']}"
        return result
    path, problem = locate_file(inner, exercise)
    if problem:
        return no_score(exercise, problem, state="failing")
    if path is None:
        return not_submitted(exercise, inner)
    rel = path.relative_to(inner)
    try:
        data = read_regular(rel, FILE_LIMIT, base=inner)
    except RefusedFile as err:  # it changed since it was located: the submission's doing
        return no_score(exercise, f"{rel.as_posix()} {err} (it changed while it was being "
                                  "read; submit it again)", state="failing")
    snapshot = Path(tempfile.mkdtemp(prefix=f"{exercise.id}-", dir=snapshots)) / path.name
    snapshot.write_bytes(data)
    return (exercise.id, str(snapshot), hint_step(inner, exercise.id),
            path.relative_to(folder).as_posix())


def copy_in(sub: Path, rel: tuple[str, ...], dest: Path, limit: int = FILE_LIMIT) -> str:
    """Copy the submission's file `sub/rel...` to `dest` through `read_regular` (no link on
    the way, no FIFO, at most `limit` bytes): '' or why not."""
    try:
        data = read_regular(Path(*rel), limit, base=sub)
    except RefusedFile as err:
        return str(err)
    dest.write_bytes(data)
    return ""


def locate_file(sub: Path, exercise: Exercise) -> tuple[Path | None, str]:
    """(the submitted file of a code exercise or None, the problem when there is one)."""
    name = exercise.path.name
    places = [p for p in (sub / name, sub / "exercises" / "promoted" / name,
                          sub / "exercises" / "suggested" / name) if os.path.lexists(p)]
    if len(places) == 1:
        return _submitted_file(sub, places[0])
    # a bounded look: a submission of a million files costs no more than WALK_LIMIT of them
    found = places or [p for p in itertools.islice(_walk(sub, SEARCH_DEPTH), WALK_LIMIT)
                       if p.name == name]
    if len(found) > 1:
        listed = ", ".join(str(p.relative_to(sub)) for p in found[:5])
        return None, f"{name} is there {len(found)} times ({listed}); submit one"
    return _submitted_file(sub, found[0]) if found else (None, "")


def _submitted_file(sub: Path, path: Path) -> tuple[Path | None, str]:
    """(path, '') when it is a regular file of the submission's own, reached through no
    symbolic link (a linked `exercises/` folder would grade a classmate's file as this
    learner's); else (None, the problem)."""
    rel = path.relative_to(sub)
    linked = _symlink_on_the_way(sub, rel.parts)
    if linked:
        return None, f"{linked} is a symbolic link; submit the files themselves"
    problem = _regular(path, FILE_LIMIT)
    return (None, f"{rel} {problem}") if problem else (path, "")


def _symlink_on_the_way(base: Path, parts: tuple[str, ...]) -> str:
    """The first of base/parts[0], base/parts[0]/parts[1], ... that is a symlink, or ''."""
    path = base
    for part in parts:
        path = path / part
        if path.is_symlink():
            return str(path.relative_to(base))
    return ""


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


def _walk(base: Path, depth: int, *, hidden: bool = False) -> Iterator[Path]:
    """Every file below `base`, `depth` folders deep at most, in name order, never following
    symlinks nor entering a tool's folder (TOOLS); hidden folders only when `hidden`."""
    for top, dirs, files in os.walk(base, followlinks=False):
        level = len(Path(top).relative_to(base).parts)
        dirs[:] = [] if level >= depth else sorted(
            d for d in dirs if d not in TOOLS and (hidden or not d.startswith(".")))
        yield from (Path(top) / f for f in sorted(files))


def not_submitted(exercise: Exercise, sub: Path | None = None) -> ExerciseResult:
    """Nothing to grade; with `sub`, the files it holds that look like a misnamed or
    misplaced copy (a .py.txt, a "(1)" download, one in a hidden or deep folder) are named."""
    name = exercise.path.name
    near = _look_alikes(sub, name) if sub is not None else []
    which = "it" if len(near) == 1 else "the one you mean"
    found = f" It holds {', '.join(near)}: rename or move {which} to {name}." if near else ""
    return no_score(exercise, f"Not attempted: the submission holds no {name} (or "
                              f"exercises/*/{name}).{found}", state="not_attempted",
                    submitted=False)


def _look_alikes(sub: Path, name: str, limit: int = 3) -> list[str]:
    """Files below `sub` (a few folders deep, hidden ones included) whose names start with
    the exercise file's stem, as visible relative paths; at most `limit`."""
    stem, found = Path(name).stem.lower(), []
    for seen, path in enumerate(_walk(sub, 2 * SEARCH_DEPTH, hidden=True)):
        if path.name.lower().startswith(stem):
            found.append(escaped(path.relative_to(sub).as_posix()))
        if len(found) >= limit or seen >= 10_000:
            break
    return found


def hint_step(sub_dir: Path, exercise_id: str) -> int:
    """The feedback-ladder step a submission records, `hints/EX.json` or, when that is absent,
    the older `.z2r/hints/EX.json` (self-reported; 0 when absent, linked or unreadable)."""
    from graders.properties.ladder import step_reached
    for rel in (("hints", f"{exercise_id}.json"), (".z2r", "hints", f"{exercise_id}.json")):
        if _symlink_on_the_way(sub_dir, rel) or not sub_dir.joinpath(*rel).is_file():
            continue
        with tempfile.TemporaryDirectory(prefix="z2r-hints-") as tmp:
            (Path(tmp) / "hints").mkdir()
            if copy_in(sub_dir, rel, Path(tmp) / "hints" / f"{exercise_id}.json"):
                return 0
            return step_reached(exercise_id, tmp)
    return 0


# ---- prediction records: plain data, read here ----------------------------------------------
def grade_record(sub_dir: Path, exercise: Exercise) -> ExerciseResult:
    """A predict-then-run exercise from the submission's record, the first of RECORD_PLACES
    that holds one (`predictions/EX.json`, `.z2r/predictions/EX.json`, `EX.json`), copied
    first (never through a symlink: a record linked to a classmate's is refused), and judged
    on the grader's own runs of the exercise's configuration (graders.predict.rerun)."""
    ex_id = exercise.id
    places = [(*place, f"{ex_id}.json") for place in RECORD_PLACES]
    rel = next((r for r in places if os.path.lexists(sub_dir.joinpath(*r))), places[0])
    with tempfile.TemporaryDirectory(prefix="z2r-record-") as tmp:
        state_root = Path(tmp) / ".z2r"
        (state_root / "predictions").mkdir(parents=True)
        linked = _symlink_on_the_way(sub_dir, rel)
        if linked:
            return no_score(exercise, f"{linked} is a symbolic link; a prediction record "
                                "must be the learner's own file, not a link", state="error")
        record = sub_dir.joinpath(*rel)
        if os.path.lexists(record):
            problem = copy_in(sub_dir, rel, state_root / "predictions" / f"{ex_id}.json")
            if problem:
                return no_score(exercise, f"{'/'.join(rel)} {problem}", state="error")
        outputs = None
        runs = sub_dir / "outputs" / "exercises" / ex_id
        if not _symlink_on_the_way(sub_dir, ("outputs", "exercises", ex_id)) and runs.is_dir():
            outputs = Path(tmp) / "outputs"
            # only the exercise's own runs (its RUNS, read from the harness's file): however
            # many folders a submission holds there, at most these few files are read
            for name in _run_names(exercise):
                dest = outputs / ex_id / name
                dest.mkdir(parents=True)
                copy_in(sub_dir, ("outputs", "exercises", ex_id, name, "metrics.json"),
                        dest / "metrics.json", METRICS_LIMIT)
        from graders.predict.recorded import recorded_result
        from graders.predict.rerun import own_runs
        try:
            result = recorded_result(exercise, state_root=state_root, outputs_root=outputs,
                                     own_runs=own_runs)
        except Exception as err:  # a record shaped in a way nobody foresaw: a verdict
            return no_score(exercise, f"the prediction record could not be read "
                                f"({type(err).__name__}: {err})", state="error")
    if os.path.lexists(record):
        result.extra_data["file"] = "/".join(rel)
    return _relabel(result, tmp, sub_dir.name)



def _run_names(exercise: Exercise) -> list[str]:
    """The run names of a predict exercise's RUNS (none when its file cannot be read)."""
    from graders.predict.definition import ExerciseDefinitionError, read_definition
    try:
        runs = read_definition(exercise.path).values.get("RUNS")
    except ExerciseDefinitionError:
        return []
    return [n for n in runs if isinstance(n, str) and n and "/" not in n
            and n not in (".", "..")] if isinstance(runs, dict) else []


def _relabel(result: ExerciseResult, scratch: str, submission: str) -> ExerciseResult:
    """Scratch paths in the texts become the submission's name (what an instructor knows),
    and what the record itself put in them (its times, its choices) is shown as text."""
    def fix(text: str) -> str:
        text = escaped(text.replace(scratch + os.sep, f"{submission}/")
                       .replace(scratch, submission))
        # A broken record's backup copy was made in the scratch folder, not the submission.
        return "\n".join(line for line in text.split("\n")
                         if not line.startswith("It was left as it is, and a copy was saved"))
    result.message = fix(result.message)
    result.next_step = fix(result.next_step)
    for test in result.tests:
        test.output = fix(test.output)
    return result
