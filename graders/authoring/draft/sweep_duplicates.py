"""Which existing predict-then-run exercises a knob of `draft predict` (sweep.py) reproduces
(a duplicate, not written) or overlaps (it turns a configuration key they turn too), read
from the exercises themselves and decided by their own predicates."""

from __future__ import annotations

from pathlib import Path

from graders.authoring.draft.knobs import BASE_CONFIG, Knob
from graders.authoring.draft.sweep_effects import BASE
from graders.metadata import MetadataError, find_exercises


# ---- duplicates ------------------------------------------------------------------------------
def _config_change(configs: list[dict]) -> dict:
    """{key: (base value, changed value)} between two run configs (seed aside)."""
    a, b = configs
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b))
            if k != "seed" and a.get(k) != b.get(k)}


def _same_way(mine: tuple, theirs: tuple) -> bool:
    if mine[0] != theirs[0]:
        return False
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*mine, *theirs)):
        return (mine[1] > mine[0]) == (theirs[1] > theirs[0])
    return mine[1] == theirs[1]


def _predict_changes(root: Path) -> list[tuple]:
    """(exercise, its base run's name, its other run's name, {key: (base, changed)}) of every
    existing predict-then-run exercise that compares the exercise configuration with one
    other configuration (the only ones a knob can be compared with)."""
    from graders.predict.definition import ExerciseDefinitionError
    from graders.predict.exercise import load_exercise
    plain = {k: v for k, v in BASE_CONFIG.items() if k != "seed"}
    found = []
    for exercise in find_exercises(root):
        if exercise.kind != "predict":
            continue
        try:
            ex = load_exercise(exercise)
        except (ExerciseDefinitionError, MetadataError, OSError):
            continue  # an existing file that does not load is promote's business, not ours
        if len(ex.runs) != 2:
            continue
        names = list(ex.runs)
        configs = [{k: v for k, v in ex.runs[n]["config"].items() if k != "seed"} for n in names]
        if plain not in configs:
            continue  # another base configuration: not comparable
        base_name = names[configs.index(plain)]
        other = names[1 - names.index(base_name)]
        found.append((ex, base_name, other, _config_change([ex.runs[base_name]["config"],
                                                            ex.runs[other]["config"]])))
    return found


def duplicate_of(knob: Knob, runs: dict[str, list[dict]], root: Path) -> str | None:
    """The id of an existing predict-then-run exercise this knob reproduces, or None: one that
    turns a configuration key of this knob the same way, and whose intended choice holds on
    this knob's measurements at every seed (its own predicates decide)."""
    from graders.authoring.predict_claims import intended_choices
    from graders.predict.exercise import measured_outcome
    mine = _config_change([BASE_CONFIG, {**BASE_CONFIG, **knob.config}])
    for ex, base_name, other, theirs in _predict_changes(root):
        if not any(k in theirs and _same_way(v, theirs[k]) for k, v in mine.items()):
            continue
        intended = intended_choices(ex)
        if len(intended) != 1:
            continue
        try:
            same = all(measured_outcome(ex, {base_name: b, other: c})[0] == intended[0]
                       for b, c in zip(runs[BASE], runs[knob.name], strict=True))
        except (KeyError, TypeError, ValueError, ArithmeticError):
            same = False
        if same:
            return ex.id
    return None


def _same_key(mine: tuple, theirs: tuple) -> bool:
    """Two changes of one configuration key that ask about the same thing: a number moved
    either way (fewer or more steps), or a mode set to the same value (one `--break` mode is
    not another)."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*mine, *theirs)):
        return True
    return mine == theirs


def overlaps_of(knob: Knob, root: Path) -> list[dict]:
    """The existing predict-then-run exercises that turn a configuration key this knob turns
    too ([{"exercise": id, "key": KEY}]): not duplicates (duplicate_of decides that), but a
    learner who did them has seen that key move."""
    mine = _config_change([BASE_CONFIG, {**BASE_CONFIG, **knob.config}])
    return [{"exercise": ex.id, "key": key} for ex, _, _, theirs in _predict_changes(root)
            for key in sorted(set(mine) & set(theirs)) if _same_key(mine[key], theirs[key])]
