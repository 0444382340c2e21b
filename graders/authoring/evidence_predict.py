"""Evidence items 1-5 for a predict-then-run exercise (see graders/authoring/evidence.py).

The learner's own commands run in private folders: a check before any prediction, then the
intended prediction and a real run; the reference at several seeds must land in exactly one
choice, the intended one, each time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from pathlib import Path
from typing import Any

from graders.authoring.evidence import (
    Check,
    Item,
    budget_of,
    metadata,
    run_checks,
    score,
    timed,
    unusable,
)
from graders.metadata import Exercise, MetadataError


@dataclasses.dataclass
class PredictContext:
    exercise: Exercise
    ex: Any                       # the loaded predict exercise (graders.predict)
    seeds: list[int]
    work: Path
    letter: str | None            # the intended choice, when the answer key names exactly one
    key_problems: list[str]
    check: Any = None             # the check's result after the intended prediction
    check_seconds: float = 0.0

    @property
    def outputs(self) -> Path:
        return self.work / "outputs"

    @property
    def state(self) -> Path:
        return self.work / "state"


def _key_problems(ex: Any, intended: list[str]) -> list[str]:
    from graders.authoring.predict_claims import explanation
    from graders.predict.runs import REQUIRED_METRICS
    problems = []
    if len(intended) != 1:
        problems.append(f"the answer hash matches {len(intended)} choices "
                        f"({', '.join(intended) or 'none'}); regenerate it with "
                        f"python -m graders.predict.keys {ex.id} CHOICE FILE")
    elif not explanation(ex, intended[0]):
        problems.append("the sealed explanation does not open with the intended choice")
    unknown = sorted({run for _, run, key in ex.numbers if run not in ex.runs}
                     | {key for _, _, key in ex.numbers if key not in REQUIRED_METRICS})
    if unknown:
        problems.append(f"NUMBERS name runs or metrics the runs do not have: {unknown}")
    return problems


def _predict_then_check(ctx: PredictContext, item: Item) -> None:
    """Before a prediction the check is not complete; the intended prediction, settled by a
    real run, is."""
    from graders.predict import grade_predict, predict
    ex, folders = ctx.ex, {"state_root": ctx.state, "outputs_root": ctx.outputs}
    before = grade_predict(ex, run=False, **folders)
    item.saw(f"before any prediction: {before.state_label}, {score(before)}")
    if before.passed or before.score:
        item.problem("a check without a prediction must not complete the exercise")
    if ctx.letter is None:
        item.problem("fix the answer key (item 4), then promote again",
                     "the intended choice is unknown (see 4.): no run made")
    else:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = predict(ex, ctx.letter, **folders)
        if code != 0:
            item.problem(f"python -m graders predict {ex.id} {ctx.letter} failed (exit {code})")
        else:
            ctx.check, ctx.check_seconds = timed(lambda: grade_predict(ex, run=True, **folders))
            check, extra = ctx.check, ctx.check.extra_data
            item.saw(f"predicted the intended choice, then checked: {check.state_label}, "
                     f"{score(check)}, outcome {extra.get('outcome')}")
            if check.state != "checked":
                first = check.message.splitlines()[0] if check.message else check.state
                item.problem(f"the check did not settle the prediction: {first}")
            elif extra.get("outcome") != ctx.letter or "Why:" not in check.message:
                item.problem("the reference run does not produce the intended outcome (see 3.)")
    check = ctx.check
    item.facts = {"before": before.state, "check": check.state if check else None,
                  "outcome": check.extra_data.get("outcome") if check else None}


def _choices_exclusive(ctx: PredictContext, item: Item) -> None:
    """No measurement makes two choices hold (the kill matrix of a predict exercise)."""
    from graders.authoring.predict_claims import overlapping_choices
    overlap = overlapping_choices(ctx.ex)
    if overlap is None:
        item.saw("no stored implementations to kill; instead, a derandomized search of "
                 "measurements found none on which two choices hold")
        return
    metrics, holding = overlap
    shown = {run: {k: round(v, 3) for k, v in m.items()} for run, m in metrics.items()}
    item.problem(f"make the PREDICATES of {ctx.exercise.relpath()} disjoint (leave a gap "
                 "between them rather than overlap)",
                 f"choices {', '.join(holding)} all hold on {shown}")
    item.facts = {"overlap": holding}


def _one_outcome_per_seed(ctx: PredictContext, item: Item) -> None:
    from graders.authoring.predict_claims import (
        RunProblem,
        false_claims,
        outcome_of,
        reference_outcomes,
    )
    ex, letter, seeds = ctx.ex, ctx.letter, ctx.seeds
    fix = ("adjust the predicates or the exercise configuration so the reference lands in "
           "exactly one choice at every seed")
    outcomes, rest = [], seeds
    if ctx.check is not None and ctx.check.state == "checked":  # the check's run is seed 0's
        metrics = {name: json.loads((ctx.outputs / ex.id / name / "metrics.json").read_text())
                   for name in ex.runs}
        outcomes.append(outcome_of(ex, seeds[0], metrics))
        rest = seeds[1:]
    item.saw(f"reference seeds {', '.join(map(str, seeds))}:")
    try:
        outcomes += reference_outcomes(ex, rest)
    except RunProblem as err:
        item.problem(f"the reference failed: {err}: {fix}")

    def label(key: str) -> str:  # "run.metric"; the run name only matters with several runs
        return key.split(".", 1)[1] if len(ex.runs) == 1 else key

    for o in outcomes:
        numbers = ", ".join(f"{label(k)} {v:.3g}" if isinstance(v, float) else
                            f"{label(k)} {v}" for k, v in o.numbers(ex).items())
        item.saw(f"  seed {o.seed}: holding {', '.join(o.holding) or 'none'} ({numbers})")
    for o in outcomes:
        if len(o.holding) != 1:
            seen = (f"seed {o.seed}: {len(o.holding)} choices hold "
                    f"({', '.join(o.holding) or 'none'}): ambiguous")
        elif letter is not None and o.outcome != letter:
            seen = f"seed {o.seed}: {o.outcome} holds, not the intended choice"
        elif letter is not None and false_claims(ex, letter, o.metrics):
            seen = (f"seed {o.seed}: choice {letter}'s text says "
                    f"{'; '.join(false_claims(ex, letter, o.metrics))}, which the run "
                    "contradicts")
        else:
            continue
        item.problem(f"{seen}: {fix}", seen)
    item.facts = [[o.seed, o.holding] for o in outcomes]


def _metadata(ctx: PredictContext, item: Item) -> None:
    metadata(ctx.exercise, item, ctx.key_problems)


def _time_budget(ctx: PredictContext, item: Item) -> None:
    budget = budget_of(ctx.exercise)
    item.title = f"learner check within its time budget ({budget:g} s)"
    if ctx.check is None:
        item.problem("see item 1", "not measured: the check did not run")
        return
    item.saw(f"python -m graders check {ctx.ex.id} (runs the toy): "
             f"{ctx.check_seconds:.1f} s of CPU")
    if ctx.check_seconds > budget:
        item.problem(f"the check took {ctx.check_seconds:.1f} CPU s: keep the runs --toy-only "
                     "and small, or set EXERCISE['check_budget_s']")


PREDICT_CHECKS = (
    Check(1, "stub_and_solution", "stub fails, solution passes (predict, then check)",
          _predict_then_check),
    Check(2, "kill_matrix", "choices exclusive (the kill matrix of a predict exercise)",
          _choices_exclusive),
    Check(3, "stable", "exactly one choice, the intended one, at every seed",
          _one_outcome_per_seed),
    Check(4, "metadata", "prompt, hint and choices (or the graded function) present", _metadata),
    Check(5, "time_budget", "learner check within its time budget", _time_budget),
)


def predict_seeds(exercise: Exercise, count: int) -> list[int]:
    """`count` reference seeds from the exercise's base seed (0 when it cannot be loaded: the
    items then report why)."""
    from graders.authoring.predict_claims import base_seed
    from graders.predict.exercise import load_exercise
    try:
        first = base_seed(load_exercise(exercise))
    except Exception:  # reported by the items themselves
        first = 0
    return list(range(first, first + count))


def predict_evidence(exercise: Exercise, seeds: list[int], work: Path) -> list[Item]:
    """Items 1-5 for a predict-then-run exercise."""
    from graders.authoring.predict_claims import intended_choices
    from graders.predict.definition import ExerciseDefinitionError
    from graders.predict.exercise import load_exercise
    try:
        ex = load_exercise(exercise)
        if ex.definition is not None:  # read, not run, so far: does it load in its child?
            ex.definition.probe()
    except (ExerciseDefinitionError, MetadataError, OSError) as err:
        return unusable(PREDICT_CHECKS, exercise, str(err), "fix the exercise file first")
    intended = intended_choices(ex)
    context = PredictContext(exercise, ex, seeds, work,
                             intended[0] if len(intended) == 1 else None,
                             _key_problems(ex, intended))
    return run_checks(PREDICT_CHECKS, context)
