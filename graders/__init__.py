"""Grading for the chapter's exercises: property-based graders (bughunt, completion),
predict-then-run (graders.predict), and the `python -m graders` CLI.

`import graders` stays light (no torch): `graders.metadata` and `graders.results` are pure
stdlib; the property graders load torch only when something is graded.

    from graders import grade
    result = grade("ex3")                      # the learner's file
    result = grade("ex3", impl_path="my.py")   # another implementation in its place
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from graders.metadata import Exercise
    from graders.results import ExerciseResult

__all__ = ["environment_problem", "grade"]

NEEDED = ("torch", "hypothesis", "numpy")


def environment_problem() -> str:
    """'' when this interpreter can grade, else one line saying what to type instead (a learner
    who runs the system's pytest or python instead of the project's .venv)."""
    import importlib.util
    missing = [name for name in NEEDED if importlib.util.find_spec(name) is None]
    if not missing:
        return ""
    from graders.metadata import ROOT as root  # the course checkout
    return (f"this Python ({sys.executable}) has no {', '.join(missing)}: the chapter's tools "
            f"live in {root / '.venv'}. Run `source .venv/bin/activate` in {root} first "
            "(after `make test` or `make run` created it), then the same command again.")


def grade(exercise: Exercise | str, impl_path: str | Path | None = None, *,
          root: str | Path | None = None, time_limit: float | None = None) -> ExerciseResult:
    """Grade one exercise (an Exercise or its id), dispatching by kind. See graders.grading."""
    from graders.grading import grade as _grade
    return _grade(exercise, impl_path, root=root, time_limit=time_limit)
