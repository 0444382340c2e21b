"""A predict-then-run exercise as the graders read it: its plain data from the file's syntax
tree, its predicates run in an evaluator child (graders.predict.definition); the outcome the
predicates give on measured metrics, and the numbers shown beside it."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from graders.metadata import ExerciseNotFound, MetadataError, find_exercises, get_exercise
from graders.predict.definition import (
    Definition,
    ExerciseDefinitionError,
    read_definition,
)
from graders.predict.keys import is_intended

KEY_FIELDS = ("answer_salt", "answer_sha256", "explanation_sealed")  # absent in a release


LOAD_ERRORS = (ExerciseNotFound, MetadataError, ExerciseDefinitionError, TypeError, OSError)


@dataclasses.dataclass
class PredictExercise:
    """What this module needs of an exercise: its metadata, runs, numbers and predicates."""
    id: str
    path: Path
    meta: dict
    runs: dict
    numbers: list
    predicates: dict
    claims: dict = dataclasses.field(default_factory=dict)  # choice -> [f(metrics) -> bool]
    definition: Definition | None = None    # what was read of the file; its rules' child

    @property
    def choices(self) -> dict:
        return self.meta["choices"]

    def predict_command(self) -> str:
        return f"python -m graders predict {self.id} {'|'.join(self.choices)}"

    def check_command(self) -> str:
        return f"python -m graders check {self.id}"

    @property
    def keyed(self) -> bool:
        """Whether this copy holds the answer key (a course checkout) or not (a release)."""
        return all(k in self.meta for k in KEY_FIELDS)

    def intended(self, choice: str | None) -> bool | None:
        """Whether `choice` is the intended outcome; None when this copy has no key."""
        return is_intended(self.meta, choice) if self.keyed else None


class Rule:
    """One predicate or claim of an exercise file, as the trusted side holds it: the name and
    docstring read from the file, its verdict on a measurement computed in the evaluator
    child (`Definition.verdict`); raises PredicateError when the rule raised there."""

    def __init__(self, definition: Definition, choice: str, function: str,
                 claim: int | None = None):
        self.definition, self.choice, self.claim = definition, choice, claim
        self.__name__ = function
        self.__doc__ = definition.docs.get(function, "")

    def __call__(self, metrics: dict) -> bool:
        answer = self.definition.verdict(metrics)
        if self.claim is None:
            return answer["holds"][self.choice]
        return answer["claims"][self.choice][self.claim]

    def __repr__(self) -> str:
        return f"<rule {self.__name__} of {self.definition.path.name}>"


def _exercise_file(exercise) -> Path:
    """Accept an Exercise of graders.metadata (or anything with a .path), an id, or a path."""
    if isinstance(exercise, os.PathLike) or (isinstance(exercise, str)
                                             and exercise.endswith(".py")):
        return Path(exercise)
    if isinstance(exercise, str):
        return get_exercise(exercise).path  # ExerciseNotFound lists the valid ids
    if getattr(exercise, "path", None) is not None:
        return Path(exercise.path)
    raise TypeError(f"cannot find the file of exercise {exercise!r}")


def _predict_ids() -> str:
    try:
        return ", ".join(e.id for e in find_exercises() if e.kind == "predict")
    except MetadataError:
        return "(unknown: an exercise file's metadata is broken)"


def load_exercise(exercise) -> PredictExercise:
    """The exercise file's definitions, read without running it (its predicates run in an
    evaluator child when they are asked), and its shape checked."""
    if isinstance(exercise, PredictExercise):
        return exercise
    path = _exercise_file(exercise)
    definition = read_definition(path)
    values = definition.values
    meta = values.get("EXERCISE")
    runs = values.get("RUNS")
    numbers = values.get("NUMBERS")
    rules = definition.rules
    if isinstance(meta, dict) and meta.get("kind") not in (None, "predict"):
        raise ExerciseDefinitionError(
            f"{meta.get('id', path.stem)} is a {meta['kind']} exercise, not predict-then-run "
            f"(those are: {_predict_ids()})")
    problems = []
    if not isinstance(meta, dict):
        problems.append("EXERCISE is not a metadata dict")
    else:
        for key in ("id", "title", "prompt", "choices"):
            if key not in meta:
                problems.append(f"EXERCISE lacks {key!r}")
        # the key is all or nothing: a learner release strips all three, a course checkout
        # holds all three; one or two is a broken edit
        keyed = [k for k in KEY_FIELDS if k in meta]
        if keyed and len(keyed) != len(KEY_FIELDS):
            problems.append(f"EXERCISE has {', '.join(keyed)} but not "
                            f"{', '.join(k for k in KEY_FIELDS if k not in keyed)}")
        if isinstance(rules, dict) and isinstance(meta.get("choices"), dict) \
                and set(rules) != set(meta["choices"]):
            problems.append("PREDICATES and EXERCISE['choices'] name different letters")
    if not isinstance(runs, dict) or not runs or not all(
            isinstance(r, dict) and "argv" in r and "config" in r for r in runs.values()):
        problems.append("RUNS must map run names to {'argv': [...], 'config': {...}}")
    if not isinstance(rules, dict) or not all(definition.defined(f) for f in rules.values()):
        problems.append("PREDICATES must map each choice to a function")
    if not isinstance(numbers, list):
        problems.append("NUMBERS must list (label, run, key)")
    if not all(definition.defined(f) and definition.docs[f].strip()
               for fns in definition.claims.values() for f in fns):
        problems.append("CLAIMS must map a choice to functions with a docstring each (the "
                        "numbers its text states)")
    if problems:
        raise ExerciseDefinitionError(f"{path}: " + "; ".join(problems))
    predicates = {c: Rule(definition, c, f) for c, f in rules.items()}
    claims = {c: [Rule(definition, c, f, i) for i, f in enumerate(fns)]
              for c, fns in definition.claims.items()}
    return PredictExercise(meta["id"], path, meta, runs, numbers, predicates, claims,
                           definition)


# --- outcome ----------------------------------------------------------------------------------
def measured_outcome(ex: PredictExercise, metrics: dict) -> tuple[str | None, list[str]]:
    """(the one choice whose predicate holds, or None; every choice that holds)."""
    holding = [c for c, pred in ex.predicates.items() if pred(metrics)]
    return (holding[0] if len(holding) == 1 else None), holding


def number_text(value) -> str:
    return str(value) if isinstance(value, int) else f"{value:.3f}"


def measured_numbers(ex: PredictExercise, metrics: dict) -> dict[str, float]:
    """The numbers behind the outcome, keyed "run.metric" (stable names for the record)."""
    return {f"{run}.{key}": metrics[run][key] for _, run, key in ex.numbers}


def question_text(ex: PredictExercise) -> str:
    """The question and its choices, as `check` shows them before a prediction: nothing
    measured, nothing explained."""
    lines = ["The question:", "", wrap(ex.meta["prompt"], "  "), ""]
    lines += [wrap(f"({c}) {text}", "  ", "      ") for c, text in ex.choices.items()]
    return "\n".join(lines)


def wrap(text: str, first: str, rest: str | None = None, width: int = 92) -> str:
    import textwrap
    return textwrap.fill(" ".join(text.split()), width, initial_indent=first,
                         subsequent_indent=first if rest is None else rest)

