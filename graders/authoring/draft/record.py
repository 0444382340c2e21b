"""A draft's record for the instructor, and what the drafts must not collide with.

What qualified a draft (the mutation and the correct expression it breaks, the measured
direction of a knob's effect) gives its answer away, so it is never written into the exercise
file: it goes to `exercises/drafts/exN.json` (graders.metadata.draft_record_path), which the
learner release leaves out and promotion leaves where it is (keyed by the id, which promotion
keeps). graders.metadata reads it back as the exercise's `draft`.

Also here, because both generators need them: the smallest free ids, and which reference
functions the exercises already grade, read from their metadata (EXERCISE["reference"], or an
agreement grader's "reference"), never from a list kept by hand.
"""

from __future__ import annotations

import json
from pathlib import Path

from graders.metadata import DRAFTS, Exercise, draft_record_path, find_exercises
from graders.metadata.schema import validate_draft
from reference.atomic import create_atomic


class RecordExists(FileExistsError):
    """A draft's record is already there: the id is someone else's (nothing is overwritten)."""


def free_ids(root: Path, count: int) -> list[str]:
    """The `count` smallest ids no exercise, solutions folder or draft record uses."""
    taken = {e.id for e in find_exercises(root)}
    solutions = root / "exercises" / "solutions"
    if solutions.is_dir():
        taken |= {p.name for p in solutions.iterdir() if p.is_dir()}
    for status in ("suggested", "promoted"):
        folder = root / "exercises" / status
        if folder.is_dir():
            taken |= {p.name.split("_", 1)[0] for p in folder.glob("ex*_*.py")}
    drafts = root.joinpath(*DRAFTS)
    if drafts.is_dir():  # a record left by a deleted draft keeps its id from a new one
        taken |= {p.stem for p in drafts.glob("ex*.json")}
    out, n = [], 1
    while len(out) < count:
        if f"ex{n}" not in taken:
            out.append(f"ex{n}")
        n += 1
    return out


def write_record(root: Path, exercise_id: str, file_name: str, record: dict) -> Path:
    """Write the draft's record, atomically and never over an existing one (RecordExists)."""
    path = draft_record_path(root, exercise_id)
    body = {"exercise": exercise_id, "file": file_name, **record}
    validate_draft(path, body)  # what graders.metadata will read back must be valid now
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(body, indent=1, ensure_ascii=False) + "\n"
    try:
        create_atomic(path, text.encode("utf-8"))
    except FileExistsError:
        raise RecordExists(f"{path} exists already: {exercise_id} is taken") from None
    return path


def reference_of(exercise: Exercise) -> str | None:
    """The reference function a code exercise grades, from its metadata: EXERCISE["reference"],
    else an agreement grader's "reference", else the graded function's own name (a drafted
    function keeps the reference's name); None for a predict-then-run exercise."""
    if exercise.kind not in ("bughunt", "completion") or not exercise.function:
        return None
    grader = exercise.grader
    return exercise.meta.get("reference") or (
        grader.get("reference") if isinstance(grader, dict) else None) or exercise.function


def graded_functions(root: Path) -> dict[str, list[dict]]:
    """{reference function: [{"exercise": id, "function": the graded name}, ...]} for every
    code exercise under `root` (reference_of says how it is read)."""
    found: dict[str, list[dict]] = {}
    for exercise in find_exercises(root):
        reference = reference_of(exercise)
        if reference is not None:
            found.setdefault(reference, []).append({"exercise": exercise.id,
                                                    "function": exercise.function})
    return found


def overlap_text(overlaps: list[dict]) -> str:
    """One line for the generator's output: which exercises already grade this function."""
    return "; ".join(f"overlaps {o['exercise']}, which already grades it as {o['function']}"
                     if "function" in o else
                     f"overlaps {o['exercise']}, which also turns {o['key']}"
                     for o in overlaps)
