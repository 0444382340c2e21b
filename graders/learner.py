"""The learner's loop around the graders: which exercises the chapter has, where each one stands
(fast), and what comes after a pass.

- `chapter_exercises(root)`: the chapter's own list (`[[exercises]]` in chapter/chapter.toml),
  so a deleted file is *missing*, with the command that restores it, instead of silently
  absent; an exercise file the list does not name yet (a new candidate) is listed after them.
- `standing(...)`: where an exercise stands, without regrading when nothing changed: a code
  exercise's verdict comes from the verdict cache (graders/verdicts.py) when it holds one for
  the file's present bytes under the present graders.
- `after_pass(...)`: the reflection's model answer and the next step (the next exercise and its
  page section), or, once every exercise is complete, the chapter's total and how to hand in.
- `copies(...)`: files that look like a copy of an exercise's file in the wrong place, found
  with grade-dir's own finder (graders/instructor/intake.py).
- `watch(...)`: watch mode: an exercise file graded again each time it is saved.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

from graders.metadata import Exercise, MetadataError, find_exercises
from graders.metadata.files import literals_in, read_literal
from graders.results import COMPLETE_STATES, ExerciseResult
from graders.verdicts import cached, file_digest, verdict

HAND_IN = "python -m graders submit"
PAGE = "build/site/index.html"


# ---- the chapter's exercises -----------------------------------------------------------------
@dataclasses.dataclass
class ChapterEntry:
    """One exercise of the chapter: its id, its file's name, the page section that teaches it,
    and its Exercise when the file is there (None: missing)."""
    id: str
    file: str
    section: str = ""
    exercise: Exercise | None = None

    @property
    def number(self) -> int:
        return int(self.id[2:]) if self.id[2:].isdigit() else 10**6

    @property
    def missing(self) -> bool:
        return self.exercise is None


def chapter_list(root: Path) -> list[dict]:
    """The `[[exercises]]` of root/chapter/chapter.toml ([] when there is no chapter file or
    it lists none): [{"id", "file", "section"}], in the chapter's order."""
    path = Path(root) / "chapter" / "chapter.toml"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return []  # the page's own check reports a broken chapter file; the files still count
    listed = data.get("exercises", [])
    return [e for e in listed if isinstance(e, dict) and isinstance(e.get("id"), str)
            and isinstance(e.get("file"), str)] if isinstance(listed, list) else []


def chapter_exercises(root: Path) -> list[ChapterEntry]:
    """The chapter's exercises in its order, each with its Exercise or missing, then any
    exercise file found under exercises/ that the chapter does not list. Raises
    MetadataError as find_exercises does (a broken file, an id found twice)."""
    found = {e.id: e for e in find_exercises(root)}
    entries = []
    for item in chapter_list(root):
        exercise = found.pop(item["id"], None)
        entries.append(ChapterEntry(item["id"], exercise.path.name if exercise else item["file"],
                                    str(item.get("section", "")), exercise))
    entries += [ChapterEntry(e.id, e.path.name, "", e)
                for e in sorted(found.values(), key=lambda e: e.number)]
    return entries


def find_entry(root: Path, exercise_id: str) -> ChapterEntry | None:
    """The chapter's entry for an id ("ex3", "3", "EX3"), or None."""
    wanted = str(exercise_id).strip().lower()
    wanted = f"ex{wanted}" if wanted.isdigit() else wanted
    return next((e for e in chapter_exercises(root) if e.id == wanted), None)


def restore_command(root: Path, entry: ChapterEntry) -> str:
    """The command that brings a missing exercise file back: from git when the checkout's last
    commit holds it, else where it belongs (from the course's copy)."""
    tracked = _tracked_path(Path(root), entry.file)
    if tracked:
        return f"git checkout HEAD -- {tracked}"
    return (f"copy exercises/suggested/{entry.file} back from the course's copy of the "
            "chapter (this folder is no git checkout that holds it)")


def _tracked_path(root: Path, name: str) -> str:
    """exercises/{suggested,promoted}/NAME as the checkout's HEAD holds it, or ''."""
    wanted = [f"exercises/{status}/{name}" for status in ("promoted", "suggested")]
    try:
        done = subprocess.run(["git", "-C", str(root), "ls-tree", "--name-only", "HEAD", "--",
                               *wanted], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    found = done.stdout.split() if done.returncode == 0 else []
    return found[0] if found else ""


def head_metadata(root: Path, entry: ChapterEntry) -> dict:
    """The EXERCISE literal of a missing file as the checkout's last commit holds it (read from
    its bytes, never run), or {} (no git, not committed, unreadable)."""
    tracked = _tracked_path(Path(root), entry.file)
    if not tracked:
        return {}
    try:
        done = subprocess.run(["git", "-C", str(root), "show", f"HEAD:{tracked}"],
                              capture_output=True, timeout=10)
        found = literals_in(done.stdout, ["EXERCISE"], tracked) if done.returncode == 0 \
            else {}
    except (OSError, subprocess.SubprocessError, MetadataError):
        return {}
    meta = found.get("EXERCISE", ({}, 0))[0]
    return meta if isinstance(meta, dict) else {}


def missing_text(root: Path, entry: ChapterEntry) -> str:
    """What a command says of a missing exercise: what is gone, how to get it back, and any
    copy of it found in the wrong place."""
    lines = [f"{entry.id}: missing. The chapter's exercise file {entry.file} is not in "
             f"exercises/suggested/ or exercises/promoted/.",
             f"Restore it:  {restore_command(root, entry)}"]
    near = copies(root, entry.file)
    if near:
        lines.append(copies_text(near, entry.file, entry.id))
    return "\n".join(lines)


def copies(root: Path, name: str, graded: Path | None = None) -> list[str]:
    """Files of the checkout that look like a copy of exercise file `name` (the same name in
    another folder, a "(1)" download, a .py.txt), as paths relative to root: grade-dir's own
    look-alike finder, run on each top-level folder of the checkout but the hidden ones (a
    .venv would use up its budget) and on the files at the top. `graded`, the file the graders
    read, is not a copy of itself."""
    from graders.instructor.intake import TOOLS, _look_alikes
    root = Path(root)
    stem = Path(name).stem.lower()
    skip = {graded.resolve()} if graded is not None else set()
    found = []
    try:
        children = sorted(root.iterdir())
    except OSError:
        return []
    for child in children:
        if child.name.startswith(".") or child.name in TOOLS or child.is_symlink():
            continue
        if child.is_dir():
            found += [f"{child.name}/{rel}" for rel in _look_alikes(child, name, limit=5)]
        elif child.name.lower().startswith(stem):
            found.append(child.name)
    return [p for p in found if (root / p).resolve() not in skip][:5]


def copies_text(near: list[str], name: str, exercise_id: str) -> str:
    """The note naming look-alike copies, with what to do about them."""
    which = "it" if len(near) == 1 else "the one you mean"
    where = near[0] if len(near) == 1 else "PATH"
    return (f"Found what looks like a copy: {', '.join(near)}. The graders read only "
            f"exercises/suggested/{name} (or exercises/promoted/): move {which} there, or "
            f"grade it where it is:  python -m graders check {exercise_id} --impl {where}")


# ---- where the chapter stands ----------------------------------------------------------------
@dataclasses.dataclass
class Standing:
    """One exercise's row: its entry, state ("missing" beside the results' states), score,
    maximum (None when the file is missing) and next command."""
    entry: ChapterEntry
    state: str
    score: float
    max_score: float | None
    next_step: str

    @property
    def complete(self) -> bool:
        return self.state in COMPLETE_STATES


def standing(root: Path, entry: ChapterEntry, grade: Callable[[Exercise], ExerciseResult] | None,
             time_limit: float | None = None, known: dict[str, ExerciseResult] | None = None
             ) -> Standing:
    """Where one exercise stands, running nothing that has run before: a predict-then-run
    exercise from its record, a code exercise from the verdict cache (graded with `grade`
    only when its file or the graders changed; without `grade`, its state is then "unknown");
    `known`: results just computed."""
    exercise = entry.exercise
    if exercise is None:
        return Standing(entry, "missing", 0.0, None, restore_command(root, entry))
    if known and exercise.id in known:
        result = known[exercise.id]
        return Standing(entry, result.state, result.score, result.max_score,
                        result.next_step)
    if exercise.kind == "predict":
        from graders.grading import GraderUnavailable, load_predict
        try:
            state, next_step = load_predict().predict_status(exercise)
        except GraderUnavailable as err:
            state, next_step = "error", str(err)
        except Exception as err:  # its own trouble, shown in the row
            state, next_step = "error", f"{type(err).__name__}: {err}"
        score = exercise.points if state in COMPLETE_STATES else 0.0
        return Standing(entry, state, score, exercise.points, next_step)
    if grade is None:
        found = cached(exercise, None, time_limit)
        if found is None:
            return Standing(entry, "unknown", 0.0, exercise.points,
                            f"pytest -k {exercise.id}")
    else:
        found, _ = verdict(exercise, lambda: grade(exercise), time_limit)
    return Standing(entry, found["state"], float(found["score"]), float(found["max_score"]),
                    found["next_step"])


def first_command(row: Standing) -> str:
    """The command that moves an exercise on, for the next-step text."""
    exercise = row.entry.exercise
    if exercise is None:
        return row.next_step
    if exercise.kind == "predict":
        return f"python -m graders predict {exercise.id}   (the question; then commit a letter)"
    return f"pytest -k {exercise.id}   (edit {exercise.relpath()} first)"


def _slug(text: str) -> str:  # as the page names its headings (site_render/build.py)
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"


def page_pointer(root: Path, entry: ChapterEntry) -> str:
    """Where on the chapter page an exercise is taught and asked."""
    built = (Path(root) / PAGE).is_file()
    where = f"{PAGE}#exercise-{entry.id}"
    section = f'the section "{entry.section}" ({PAGE}#{_slug(entry.section)}), then its card ' \
        f"{where}" if entry.section else f"its card {where}"
    return section + ("" if built else "  (python -m site_render build makes the page)")


def model_answer_text(exercise: Exercise, path: Path | None = None) -> str:
    """After a pass: the reflection's question, the learner's own sentence and the model
    answer (EXERCISE["reflection"]["model_answer"]); '' when the exercise has none."""
    spec = exercise.reflection or {}
    model = spec.get("model_answer")
    if not isinstance(model, str) or not model.strip():
        return ""
    from graders.evaluator.text import escaped
    try:  # read from the file's syntax tree, never run; shown as text
        answer = read_literal(Path(path) if path else exercise.path, spec["variable"], "")
    except Exception:
        answer = ""
    answer = escaped(answer.strip()) if isinstance(answer, str) else ""
    mine = f"Your answer: {answer}" if answer else \
        f"Your answer: (none written in {spec['variable']}; it is not graded)"
    return f"{spec['question']}\n  {mine}\n  A model answer: {' '.join(model.split())}"


def after_pass(root: Path, rows: list[Standing], passed: str | None = None) -> str:
    """The step after a pass: the next exercise not complete (after `passed` in the chapter's
    order, wrapping round) with its page section and command; when every exercise is
    complete, the chapter's total and how to hand in."""
    ids = [r.entry.id for r in rows]
    start = ids.index(passed) + 1 if passed in ids else 0
    ordered = rows[start:] + rows[:start]
    todo = [r for r in ordered if not r.complete]
    done = len(rows) - len(todo)
    if not todo:
        total = sum(r.score for r in rows)
        most = sum(r.max_score or 0 for r in rows)
        parts = ", ".join(f"{r.entry.id} {r.score:g}/{(r.max_score or 0):g}" for r in rows)
        return (f"Chapter complete: {total:g}/{most:g} points ({parts}).\n"
                f"Hand it in:  {HAND_IN}   (it writes the upload your course collects)")
    row = todo[0]
    title = f" — {row.entry.exercise.title}" if row.entry.exercise else " (missing)"
    return (f"{done} of {len(rows)} exercises complete. Next: {row.entry.id}{title}\n"
            f"  read:  {page_pointer(root, row.entry)}\n"
            f"  then:  {first_command(row)}")


def closing_text(root: Path, exercise: Exercise, rows: list[Standing],
                 path: Path | None = None) -> str:
    """Everything shown after `exercise` passed: its model answer, then the next step."""
    parts = [model_answer_text(exercise, path), after_pass(root, rows, exercise.id)]
    return "\n\n".join(p for p in parts if p)


def rows_for(root: Path, grade: Callable[[Exercise], ExerciseResult],
             time_limit: float | None = None,
             known: dict[str, ExerciseResult] | None = None) -> list[Standing]:
    """Every exercise's standing for the step after a pass. A code exercise whose verdict is
    not kept is graded only when it is what decides whether the chapter is complete (every
    other exercise is); else it is simply not complete yet, and the next step can name it."""
    entries = chapter_exercises(root)
    rows = [standing(root, entry, None, time_limit, known) for entry in entries]
    if all(r.complete or r.state == "unknown" for r in rows):
        rows = [standing(root, r.entry, grade, time_limit, known) if r.state == "unknown"
                else r for r in rows]
    return rows


def summary_line(rows: list[Standing]) -> str:
    done = sum(r.complete for r in rows)
    line = f"{done} of {len(rows)} exercises complete."
    missing = [r.entry.id for r in rows if r.state == "missing"]
    if missing:
        return line + f" Missing: {', '.join(missing)} (the restore command is in its row)."
    total = sum(r.score for r in rows)
    most = sum(r.max_score or 0 for r in rows)
    return line + f" {total:g} of {most:g} points."



# ---- watch mode ------------------------------------------------------------------------------
def _signature(root: Path, entry: ChapterEntry) -> tuple:
    """What a look at an exercise's file sees, in either folder: (folder, mtime, size) or
    nothing. Only the standard library, no inotify: a look is one stat per folder."""
    seen = []
    for status in ("suggested", "promoted"):
        try:
            info = os.stat(Path(root) / "exercises" / status / entry.file)
        except OSError:
            continue
        seen.append((status, info.st_mtime_ns, info.st_size))
    return tuple(seen)


def watch(root: Path, entries: list[ChapterEntry], regrade: Callable[[ChapterEntry], None], *,
          interval: float = 0.5, first: bool = False, say: Callable[[str], None] = print,
          looks: int | None = None) -> None:
    """Look at the exercises' files every `interval` seconds and `regrade` the one that was
    saved, once what a look sees has stayed the same for one interval (an editor that writes
    a file in steps is graded once, when it is done). A save that leaves the bytes as they
    were (a touch) grades nothing. `first`: grade each entry once at the start. Runs until
    KeyboardInterrupt (or `looks` looks, for a test)."""
    ids = [e.id for e in entries]
    files = {e.id: e.file for e in entries}
    graded = {i: _signature(root, e) for i, e in zip(ids, entries, strict=True)}
    previous = dict(graded)
    contents = {e.id: file_digest(e.exercise.path) if e.exercise else None for e in entries}

    def fresh(exercise_id: str) -> ChapterEntry:
        try:  # the file may be new, moved or renamed: read the chapter again
            found = next((e for e in chapter_exercises(root) if e.id == exercise_id), None)
        except MetadataError as err:
            say(f"error: {err}")
            return ChapterEntry(exercise_id, files[exercise_id])
        return found or ChapterEntry(exercise_id, files[exercise_id])

    if first:
        for exercise_id in ids:
            regrade(fresh(exercise_id))
    done = 0
    while looks is None or done < looks:
        time.sleep(interval)
        done += 1
        for exercise_id in ids:
            now = _signature(root, ChapterEntry(exercise_id, files[exercise_id]))
            settled = now == previous[exercise_id]
            previous[exercise_id] = now
            if not settled or now == graded[exercise_id]:
                continue
            graded[exercise_id] = now
            entry = fresh(exercise_id)
            digest = file_digest(entry.exercise.path) if entry.exercise else None
            if digest is not None and digest == contents[exercise_id]:
                continue  # saved, but its bytes are those graded last
            contents[exercise_id] = digest
            regrade(entry)
