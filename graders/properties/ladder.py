"""The feedback ladder: more help only when a learner asks for it, one step at a time.

    step 0  the report: the failing property, the smallest counterexample, what came back and
            the law it broke; never the expected value or the fix
    step 1  `python -m graders hint EX`: the exercise's hint
    step 2  again: the diagnosed misconception, when the failure pattern is a known one
    step 3  again: a worked check on one input, the right numbers beside the learner's

The step reached is kept in `hints/EX.json` at the repository root, committed with the
learner's work as `predictions/` is (so a repository hand-in carries it; a step recorded at the
older place, `.z2r/hints/EX.json`, is still read). It is shown by `pytest -k EX` and `check`
from then on, and passed to the instructor in extra_data. It costs no points.

In the code a position on the ladder is a hint step (`step_reached`, `Job.hint_step`); the
records keep the keys already out in learners' checkouts and instructors' gradebooks: the
hint file's `"level"` and extra_data's `"hint_level"`.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from graders.predict.state import legacy_root, records_root
from reference.atomic import write_json_atomic

TOP = 3
STEPS = {1: "the exercise's hint", 2: "the likely misconception", 3: "a worked check"}


def _path(exercise_id: str, root: str | os.PathLike | None = None) -> Path:
    return records_root(root) / "hints" / f"{exercise_id}.json"


def _read(path: Path) -> int | None:
    """The step a file records; None when it is absent, unreadable or out of range."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        value = data.get("level") if isinstance(data, dict) else None
    except (OSError, ValueError, RecursionError):  # ValueError: also a 5,000-digit number
        return None
    return value if isinstance(value, int) and 0 <= value <= TOP else None


def step_reached(exercise_id: str, root: str | os.PathLike | None = None) -> int:
    """The step reached (0 when none was asked for, or the file is unreadable): the committed
    record, else one left at the older place."""
    found = _read(_path(exercise_id, root))
    old = legacy_root(root)
    if found is None and old is not None:
        found = _read(old / "hints" / f"{exercise_id}.json")
    return found or 0


def advance(exercise_id: str, root: str | os.PathLike | None = None) -> int:
    """One step up (at most TOP), written atomically; the new step."""
    new = min(step_reached(exercise_id, root) + 1, TOP)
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
