"""Exercises for the page, read through `graders.metadata` (pure stdlib: the rest of `graders`
imports torch, so the module is loaded from its file, without running `graders/__init__.py`)."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path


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

    @property
    def is_predict(self) -> bool:
        return self.kind.startswith("predict")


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
        file=rel, effort=meta.get("effort"))


def load_exercises(root: Path) -> tuple[list[ExerciseView], str]:
    """(the exercises in page order, ex1, ex2, ...; an error when the metadata cannot be read:
    the page then shows it and the build warns)."""
    name = "_site_render_graders_metadata"
    spec = importlib.util.spec_from_file_location(name, root / "graders" / "metadata.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file runs
    try:
        spec.loader.exec_module(module)
        found = list(module.find_exercises(root))
    except Exception as err:  # a broken reader must not take the whole page down
        sys.modules.pop(name, None)
        return [], f"The exercise metadata could not be read ({type(err).__name__}: {err})."
    views = sorted((_view(f, root) for f in found), key=lambda v: int(v.id[2:]))
    return views, ""


def exercise_ids(root: Path) -> list[str] | None:
    """The ids the page shows (what prose links and answer folds may point at); None when the
    metadata cannot be read."""
    views, error = load_exercises(root)
    return None if error else [view.id for view in views]
