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
    file: str             # repo-relative path of the exercise file, "" when unknown
    draft: dict | None = None  # the exercise generator's DRAFT literal, when it drafted this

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


def _get(obj, name: str, default=None):
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _choices(raw) -> list[tuple[str, str]]:
    if not raw:
        return []
    if isinstance(raw, dict):
        return [(str(k), str(v)) for k, v in raw.items()]
    out = []
    for i, item in enumerate(raw):
        if isinstance(item, (list, tuple)) and len(item) == 2:
            out.append((str(item[0]), str(item[1])))
        elif isinstance(item, dict):
            key = item.get("key") or item.get("letter") or item.get("id") or chr(65 + i)
            out.append((str(key), str(item.get("text", ""))))
        else:
            out.append((chr(65 + i), str(item)))
    return out


def _view(found, root: Path) -> ExerciseView:
    meta = _get(found, "metadata") or _get(found, "meta") or {}
    path = _get(found, "path")
    rel = ""
    if path:
        try:
            rel = Path(path).resolve().relative_to(root.resolve()).as_posix()
        except ValueError:
            rel = str(path)
    return ExerciseView(
        id=str(_get(found, "id") or meta.get("id", "?")),
        kind=str(_get(found, "kind") or meta.get("kind", "")),
        status=str(_get(found, "status") or ""),
        title=str(meta.get("title", "")), prompt=str(meta.get("prompt", "")),
        hint=str(meta.get("hint", "")), points=meta.get("points", ""),
        choices=_choices(meta.get("choices")), file=rel, draft=_get(found, "draft"))


def load_exercises(root: Path, order: list[str]) -> tuple[list[ExerciseView], str, str]:
    """(exercises in page order, a note on what is not written yet, an error when the
    metadata cannot be read: the page then shows it and the build warns)."""
    module_path = root / "graders" / "metadata.py"
    if not module_path.exists():
        return [], "The exercise metadata reader (graders/metadata.py) is not there yet.", ""
    name = "_site_render_graders_metadata"
    spec = importlib.util.spec_from_file_location(name, module_path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file runs
    try:
        spec.loader.exec_module(module)
        found = list(module.find_exercises(root))
    except Exception as err:  # a broken reader must not take the whole page down
        sys.modules.pop(name, None)
        return [], "", f"The exercise metadata could not be read ({type(err).__name__}: {err})."
    views = [_view(f, root) for f in found]
    rank = {ex_id: i for i, ex_id in enumerate(order)}
    views.sort(key=lambda v: (rank.get(v.id, len(rank)), v.id))
    missing = [ex_id for ex_id in order if ex_id not in {v.id for v in views}]
    note = f"Not written yet: {', '.join(missing)}." if missing else ""
    return views, note, ""
