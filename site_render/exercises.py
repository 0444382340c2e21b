"""Exercises for the page, read through `graders.metadata` (pure stdlib: the rest of `graders`
imports torch, so the package is loaded from its folder, without running
`graders/__init__.py`: site_render.project.load_metadata)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from site_render.project import load_metadata


@dataclasses.dataclass
class ExerciseView:
    id: str
    kind: str
    status: str           # "suggested" (a candidate) or "promoted" (official)
    title: str
    prompt: str           # Markdown
    hint: str             # Markdown, may be empty
    points: object
    choices: list[tuple[str, str]]  # (letter, Markdown text); empty unless predict-then-run
    file: str             # repo-relative path of the exercise file
    effort: dict | None = None   # {"reading_minutes": N, "runs": N}: the page's time estimate
    draft: dict | None = None    # the exercise generator's DRAFT literal, when it drafted this

    @property
    def is_predict(self) -> bool:
        return self.kind.startswith("predict")

    @property
    def draft_note(self) -> dict | None:
        """What the page says about a generator's candidate: {"generator", "changed",
        "qualified"} as plain text, or None for an exercise a person wrote."""
        return draft_note(self.draft) if isinstance(self.draft, dict) else None


def _plain(value, limit: int = 6) -> str:
    """A short reading of a DRAFT entry: its own summary or description when it has one,
    else its scalar items (lists of numbers shortened to their range)."""
    if not isinstance(value, dict):
        return str(value)
    for key in ("summary", "description"):
        if isinstance(value.get(key), str) and value[key].strip():
            return value[key].strip()
    parts = []
    for key, item in value.items():
        if isinstance(item, (str, int, float)) and not isinstance(item, bool):
            parts.append(f"{key} {item}")
        elif isinstance(item, list) and item and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in item):
            parts.append(f"{key} {min(item):g} to {max(item):g}")
        elif isinstance(item, list) and all(isinstance(x, str) for x in item):
            parts.append(f"{key} {' '.join(item)}")
    return "; ".join(parts[:limit])


def draft_note(draft: dict) -> dict:
    kind = str(draft.get("kind", ""))
    changed = draft.get("knob") if kind == "predict" else draft.get("mutation")
    if isinstance(changed, dict) and isinstance(changed.get("flags"), list):
        what = f"the reference run with {' '.join(map(str, changed['flags']))}"
    else:
        what = _plain(changed) if changed is not None else "(not stated)"
    return {"generator": str(draft.get("generator", "")), "kind": kind, "changed": what,
            "qualified": _plain(draft.get("measurements", {}))}


def _view(exercise, root: Path) -> ExerciseView:
    meta = exercise.meta
    try:
        rel = exercise.path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        rel = str(exercise.path)
    return ExerciseView(
        id=exercise.id, kind=exercise.kind, status=exercise.status,
        title=str(meta["title"]), prompt=str(meta["prompt"]), hint=str(meta.get("hint", "")),
        points=meta["points"], choices=[(k, v) for k, v in (meta.get("choices") or {}).items()],
        file=rel, effort=meta.get("effort"), draft=exercise.draft)


def load_exercises(root: Path) -> tuple[list[ExerciseView], str]:
    """(the exercises in page order, ex1, ex2, ...; an error when the metadata cannot be read:
    the page then shows it and the build warns)."""
    try:
        module = load_metadata(root, "_site_render_graders_metadata")
        found = list(module.find_exercises(root))
    except Exception as err:  # a broken reader must not take the whole page down
        return [], f"The exercise metadata could not be read ({type(err).__name__}: {err})."
    views = sorted((_view(f, root) for f in found), key=lambda v: int(v.id[2:]))
    return views, ""


def exercise_ids(root: Path) -> list[str] | None:
    """The ids the page shows (what prose links and answer folds may point at); None when the
    metadata cannot be read."""
    views, error = load_exercises(root)
    return None if error else [view.id for view in views]
