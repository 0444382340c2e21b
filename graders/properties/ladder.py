"""The feedback ladder: more help only when a learner asks for it, one step at a time.

    step 0  the report: the failing property, the smallest counterexample, what came back and
            the law it broke; never the expected value or the fix
    step 1  `python -m graders hint EX`: the exercise's hint
    step 2  again: the diagnosed misconception, when the failure pattern is a known one
    step 3  again: a worked check on one input, the right numbers beside the learner's

The step reached is kept in `.z2r/hints/EX.json` (the same folder as the predictions), shown
by `pytest -k EX` and `check` from then on, and passed to the instructor in extra_data. It
costs no points.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from graders.predict.state import state_dir
from reference.atomic import write_json_atomic

TOP = 3
STEPS = {1: "the exercise's hint", 2: "the likely misconception", 3: "a worked check"}


def _path(exercise_id: str, root: str | os.PathLike | None = None) -> Path:
    return state_dir(root) / "hints" / f"{exercise_id}.json"


def level(exercise_id: str, root: str | os.PathLike | None = None) -> int:
    """The step reached (0 when none was asked for, or the file is unreadable)."""
    try:
        data = json.loads(_path(exercise_id, root).read_text(encoding="utf-8"))
        value = data.get("level", 0) if isinstance(data, dict) else 0
    except (OSError, ValueError, RecursionError):  # ValueError: also a 5,000-digit number
        return 0
    return value if isinstance(value, int) and 0 <= value <= TOP else 0


def advance(exercise_id: str, root: str | os.PathLike | None = None) -> int:
    """One step up (at most TOP), written atomically; the new step."""
    new = min(level(exercise_id, root) + 1, TOP)
    path = _path(exercise_id, root)
    write_json_atomic(path, {"level": new, "time": time.strftime("%Y-%m-%d %H:%M:%S UTC",
                                                                   time.gmtime())}, indent=None)
    return new


def next_help(exercise_id: str, reached: int) -> str:
    """One line telling how to get the next step, or '' at the top."""
    if reached >= TOP:
        return ""
    return (f"Stuck? python -m graders hint {exercise_id}  (step {reached + 1} of {TOP}: "
            f"{STEPS[reached + 1]})")
