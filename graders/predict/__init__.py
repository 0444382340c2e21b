"""Predict-then-run exercises: commit a prediction, run the experiment, let the numbers decide.

- `predict(exercise, choice, again)` records a commitment in `predictions/EX.json` (committed
  with the learner's work; `.z2r/predictions/` is still read) and prints the command that
  runs the experiment.
- `grade_predict(exercise)` reuses a run started after the latest prediction, or runs the
  reference itself (`--toy-only` at the exercise configuration, under `outputs/exercises/EX/`),
  evaluates the exercise's predicates on the measured metrics and reports. The exercise is
  complete once a prediction was committed before a real run; whether it was right is
  recorded for the instructor (`extra_data`), it is not a grade.
- `predict_status(exercise)` is the status row: state and next command, without running.

An exercise file is never imported here: its plain data is read from its syntax tree and its
predicates run in an evaluator child (`graders.predict.definition`), since a suggested file,
or a submitted checkout's, may hold any code. The intended answer never appears in plain
text: see `graders.predict.keys`. A learner release (`graders.instructor.release`) holds no key
at all: there the outcome comes from the predicates on the measured run alone, and the
explanation is the page's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
from collections.abc import Callable
from pathlib import Path

from graders.metadata import ExerciseNotFound, MetadataError, find_exercises, get_exercise
from graders.predict.definition import (
    Definition,
    ExerciseDefinitionError,
    read_definition,
)
from graders.predict.keys import is_intended, unseal
from graders.predict.runs import (
    RunEvidence,
    RunProblem,
    display_command,
    launch,
    outputs_dir,
    read_run,
    reference_sha256,
    shown_path,
)
from graders.predict.state import (
    PredictionState,
    PredictStateError,
    legacy_root,
    load_state,
    new_state,
    records_root,
    save_state,
    utc_text,
)
from graders.results import ExerciseResult, TestResult, no_score

WHY_RUN = {"missing": "no earlier run", "stale": "the earlier run predates your prediction",
           "corrupt": "the earlier metrics were unreadable",
           "mismatch": "the earlier run used another configuration or code"}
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


def _number_text(value) -> str:
    return str(value) if isinstance(value, int) else f"{value:.3f}"


def measured_numbers(ex: PredictExercise, metrics: dict) -> dict[str, float]:
    """The numbers behind the outcome, keyed "run.metric" (stable names for the record)."""
    return {f"{run}.{key}": metrics[run][key] for _, run, key in ex.numbers}


# --- results ----------------------------------------------------------------------------------
def _result(ex: PredictExercise, state: str, message: str, extra: dict | None = None,
            next_step: str = "") -> ExerciseResult:
    """One test worth the exercise's points: complete (state checked) or not."""
    points = float(ex.meta.get("points", 1))
    complete = state == "checked"
    message = message.rstrip()
    test = TestResult(f"{ex.id}: prediction committed before a real run",
                      points if complete else 0.0, points, "passed" if complete else "failed",
                      message)
    return ExerciseResult(ex.id, state, [test], {"complete": complete, **(extra or {})},
                          message, ex.meta["title"], "predict", points, next_step)


def _error(exercise, message: str) -> ExerciseResult:
    """An exercise we could not even load: still a result, with exit code 2."""
    name = str(getattr(exercise, "id", exercise))
    return no_score(exercise, message, test_name=f"{name}: prediction committed before a real "
                    "run", kind="predict", complete=False, error=message)


def _not_attempted(ex: PredictExercise) -> ExerciseResult:
    return _result(ex, "not_attempted", "Not attempted: predict first, then check. "
                   + question_text(ex), {"prediction": None}, ex.predict_command())


def question_text(ex: PredictExercise) -> str:
    """The question and its choices, as `check` shows them before a prediction: nothing
    measured, nothing explained."""
    lines = ["The question:", "", _wrap(ex.meta["prompt"], "  "), ""]
    lines += [_wrap(f"({c}) {text}", "  ", "      ") for c, text in ex.choices.items()]
    return "\n".join(lines)


def _wrap(text: str, first: str, rest: str | None = None, width: int = 92) -> str:
    import textwrap
    return textwrap.fill(" ".join(text.split()), width, initial_indent=first,
                         subsequent_indent=first if rest is None else rest)


# --- the three entry points ---------------------------------------------------------------------
def predict(exercise, choice: str | None, again: bool = False, *,
            state_root: str | os.PathLike | None = None,
            outputs_root: str | os.PathLike | None = None) -> int:
    """Commit `choice` for `exercise`; print the commitment and the run command. Exit code.
    Without a choice: the question and the command that answers it (exit 2, nothing kept)."""
    try:
        ex = load_exercise(exercise)
    except LOAD_ERRORS as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if choice is None:  # `predict EX` alone: the question, and how to answer it
        print(f"{ex.id} — {ex.meta.get('title', '')}\n\n{question_text(ex)}\n\n"
              f"Commit your answer first, then run the check:  {ex.predict_command()}")
        return 2
    letter = str(choice).strip().upper()
    if letter not in ex.choices:
        print(f"error: {choice!r} is not a choice of {ex.id}; valid choices: "
              f"{', '.join(ex.choices)}.  Example: python -m graders predict {ex.id} "
              f"{next(iter(ex.choices))}", file=sys.stderr)
        return 2
    try:
        state = _load_record(ex.id, state_root)
    except PredictStateError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    state = state or new_state(ex.id, records_root(state_root))
    latest = state.latest_prediction
    if latest and latest["choice"] == letter:
        print(f"{ex.id}: your prediction is already {letter} (committed {latest['time']}); "
              "nothing new recorded.")
        _print_next(ex, outputs_dir(outputs_root))
        return 0
    if latest and not again:
        print(f"{ex.id}: you already predicted {latest['choice']} (committed {latest['time']}).\n"
              f"To replace it with {letter}, add --again:  python -m graders predict {ex.id} "
              f"{letter} --again\n(every prediction stays in the record, and a run made before "
              "the new one will not settle it)", file=sys.stderr)
        return 2
    event = state.add_prediction(letter)
    try:
        save_state(state)
    except OSError as err:
        print(f"error: cannot record the prediction in {state.path}: {err}", file=sys.stderr)
        return 2
    count = len(state.predictions)
    print(f"{ex.id}: prediction {letter} committed at {event['time']} "
          f"(commitment {event['hash'][:16]}; {count} prediction{'s' * (count > 1)} on record).")
    if latest:
        print(f"Your earlier prediction ({latest['choice']}) stays in the record.")
    print(f"The record: {shown_path(state.path)} (commit it with your work: it is your hand-in)")
    counted = counted_prediction(state)
    if counted["hash"] != event["hash"]:  # the README's rule: revised after an outcome
        shown = state.checks[0]["time"]
        print(_wrap(f"An outcome was shown already (your check of {shown}), so {letter} is "
                    f"recorded but does not count: the prediction that counts stays "
                    f"{counted['choice']}, and the exercise stays complete. "
                    f"{ex.check_command()} shows the outcome again.", ""))
        return 0
    _print_next(ex, outputs_dir(outputs_root))
    return 0


def _print_next(ex: PredictExercise, outputs: Path) -> None:
    print(f"Now run the experiment and see what happened:\n  {ex.check_command()}")
    print("It runs the reference (or reuses runs you started after your prediction):")
    for name, spec in ex.runs.items():
        print(f"  {display_command(spec, outputs / ex.id / name)}")


def predict_status(exercise, *, state_root: str | os.PathLike | None = None) -> tuple[str, str]:
    """(state, next command) for the status table; never runs anything."""
    try:
        ex = load_exercise(exercise)
    except LOAD_ERRORS as err:
        return "error", str(err)
    try:
        state = _load_record(ex.id, state_root)
    except PredictStateError:
        return "error", f"{ex.check_command()}  (the prediction record is broken: it says why)"
    latest = state.latest_prediction if state else None
    if latest is None:
        return "not_attempted", ex.predict_command()
    counted = counted_prediction(state)
    # a check that settled the prediction that counts keeps the exercise complete, whatever
    # was predicted after its outcome was shown (recorded, never counted)
    settled = [c for c in state.checks
               if c.get("prediction_hash") in (latest["hash"], counted["hash"])]
    note = f"done (your prediction: {counted['choice']}" + (
        f"; {latest['choice']}, made after an outcome was shown, does not count)"
        if counted["hash"] != latest["hash"] else ")")
    if settled:
        return "checked", note
    return "predicted", ex.check_command()


def _load_record(exercise_id: str, state_root) -> PredictionState | None:
    """The learner's record: `predictions/EX.json`, else (at the default place) the old
    `.z2r/predictions/EX.json`, which the next save moves to the committed place."""
    return load_state(exercise_id, records_root(state_root), legacy_root(state_root))


def _committed(exercise, state_root) -> ExerciseResult | tuple:
    """(exercise, state, latest prediction), or the result that ends grading before a run:
    an unknown exercise, a broken record, or no prediction yet."""
    try:
        ex = load_exercise(exercise)
    except LOAD_ERRORS as err:
        return _error(exercise, f"error: {err}")
    try:
        state = _load_record(ex.id, state_root)
    except PredictStateError as err:
        return _result(ex, "error", str(err), {"error": "broken prediction record"})
    latest = state.latest_prediction if state else None
    if latest is None:
        return _not_attempted(ex)
    bad = [p.get("choice") for p in state.predictions if p.get("choice") not in ex.choices]
    if bad:  # a hand-made record: only the exercise's own letters can be predicted
        return _result(ex, "error", f"the prediction record holds the choice {bad[0]!r}, which "
                       f"is not one of {', '.join(ex.choices)}: it was not made by "
                       f"`python -m graders predict`", {"error": "unknown choice"})
    return ex, state, latest


def grade_predict(exercise, *, run: bool = True,
                  state_root: str | os.PathLike | None = None,
                  outputs_root: str | os.PathLike | None = None) -> ExerciseResult:
    """Grade one predict-then-run exercise (see the module docstring). With run=False the
    reference is never launched: only existing runs count (batch grading, tests)."""
    committed = _committed(exercise, state_root)
    if isinstance(committed, ExerciseResult):
        return committed
    ex, state, latest = committed
    # The prediction a run must settle: the one that counts (the last made before any outcome
    # was shown). A revision made after an outcome (`predict --again`) is recorded, not
    # counted, so it neither needs a new run nor undoes the settlement already made.
    target = counted_prediction(state)
    outputs = outputs_dir(outputs_root)
    dirs = {name: outputs / ex.id / name for name in ex.runs}
    try:
        code_sha = reference_sha256()
    except OSError as err:
        return _result(ex, "error", f"cannot read the reference program ({err})",
                       {"error": "reference missing"})
    evidence, problems = _settling_runs(ex, dirs, target, code_sha)
    ran_now: dict[str, str] = {}  # run name -> why an earlier run could not be used
    if problems and run:
        try:
            launch({n: ex.runs[n] for n in problems}, dirs)
        except RunProblem as err:
            return _result(ex, "error", str(err), {"error": "the experiment failed"})
        ran_now = {name: p.kind for name, p in problems.items()}
        fresh, problems = _settling_runs(ex, {n: dirs[n] for n in ran_now}, target, code_sha)
        evidence |= fresh
    if problems:
        text = "\n".join(f"- {name}: {p}" for name, p in problems.items())
        if run:  # we just made these runs and they still do not pass: the environment is broken
            return _result(ex, "error", f"The experiment ran but its output cannot be used:\n"
                           f"{text}", {"error": "unusable metrics"})
        return _result(ex, "predicted",
                       f"Prediction {target['choice']} is committed, but no run started after "
                       f"it settles it yet:\n{text}", {"prediction": target["choice"]},
                       ex.check_command())
    return _report(ex, state, latest, evidence, ran_now, target)


def _settling_runs(ex: PredictExercise, dirs: dict[str, Path], prediction: dict,
                   code_sha: str) -> tuple[dict[str, RunEvidence], dict[str, RunProblem]]:
    """Runs that may settle `prediction` (right configuration and code, started after it)."""
    found, problems = {}, {}
    for name, directory in dirs.items():
        spec = ex.runs[name]
        try:
            evidence = read_run(name, spec, directory, code_sha, display_command(spec, directory))
        except RunProblem as err:
            problems[name] = err
            continue
        if evidence.started_ns < prediction["time_ns"]:
            problems[name] = RunProblem(
                "stale", f"the run in {shown_path(directory)} started "
                         f"{utc_text(evidence.started_ns)}, before your prediction "
                         f"({prediction['time']}), so it cannot settle it; make a new one:\n  "
                         f"{display_command(spec, directory)}")
            continue
        found[name] = evidence
    return found, problems


def _report(ex: PredictExercise, state: PredictionState, latest: dict,
            evidence: dict[str, RunEvidence], ran_now: dict[str, str],
            target: dict | None = None) -> ExerciseResult:
    metrics = {name: ev.metrics for name, ev in evidence.items()}
    try:
        outcome, holding = measured_outcome(ex, metrics)
    except (KeyError, TypeError, ValueError, ExerciseDefinitionError) as err:
        # read_run checked the keys we know of; a rule that raised in the child says so
        return _result(ex, "error", f"a predicate could not read the metrics ({err!r})",
                       {"error": "predicate failed"})
    numbers = measured_numbers(ex, metrics)
    intended = ex.intended(outcome)
    target = target or latest   # the prediction these runs settle
    record = {
        "prediction_hash": target["hash"], "prediction": target["choice"],
        "outcome": outcome, "holding": holding, "matched": outcome == target["choice"],
        "outcome_is_intended": intended, "numbers": numbers,
        "runs": {name: ev.record() for name, ev in evidence.items()},
    }
    last = state.history[-1]
    if not (last["type"] == "check" and all(last.get(k) == v for k, v in record.items())):
        state.add_check(record)  # one entry per distinct settlement, not per `check` call
        try:
            save_state(state)
        except OSError as err:
            return _result(ex, "error", f"cannot record the check in {state.path}: {err}",
                           {"error": "state not writable"})

    lines = _runs_lines(ex, state, latest, evidence, ran_now, metrics)
    lines += _outcome_lines(ex, state, latest, outcome, holding, intended)
    lines.append("Complete: a prediction was committed before a real run.")
    return _result(ex, "checked", "\n".join(lines), _extra(state, latest, record))


def _runs_lines(ex: PredictExercise, state: PredictionState, latest: dict,
                evidence: dict[str, RunEvidence], ran_now: dict[str, str],
                metrics: dict[str, dict]) -> list[str]:
    """The report's first lines: the prediction, the runs it is judged on, their numbers."""
    predictions = state.predictions
    first = predictions[0]
    lines = [f"Your prediction: {latest['choice']} (committed {latest['time']}"
             + (f"; {len(predictions)} predictions on record, the first was {first['choice']})"
                if len(predictions) > 1 else ")")]
    for name, ev in evidence.items():
        how = f"ran just now: {WHY_RUN[ran_now[name]]}" if name in ran_now else "reused"
        lines.append(f"Run {name!r}: {shown_path(ev.directory)} ({how}; started "
                     f"{utc_text(ev.started_ns)}, {ev.metrics['provenance']['wall_time_s']} s)")
    lines.append("Measured:")
    width = max(len(label) for label, _, _ in ex.numbers)
    lines += [f"  {label:<{width}}  {_number_text(metrics[run][key])}"
              for label, run, key in ex.numbers]
    return lines


def _outcome_lines(ex: PredictExercise, state: PredictionState, latest: dict,
                   outcome: str | None, holding: list[str], intended: bool | None) -> list[str]:
    """The outcome, whether the prediction that counts matched it, and why it happened."""
    if outcome is None:
        which = ", ".join(holding) if holding else "none"
        return [_wrap(f"Outcome: the measurement matches no single choice (holding: {which}). "
                      "That is the harness's problem, not yours: tell your instructor.", "")]
    lines = [_wrap(f"Outcome: {outcome} — {ex.choices[outcome]}", "", "  ")]
    rule = (ex.predicates[outcome].__doc__ or "").strip()
    if rule:
        lines.append(_wrap(f"(it held because {rule})", "  "))
    counted = counted_prediction(state)
    if counted["hash"] != latest["hash"]:
        lines.append(_wrap(f"Your prediction {latest['choice']} was made after an outcome had "
                           f"been shown, so it is recorded but does not count; the one that "
                           f"counts is {counted['choice']}, committed before.", ""))
    if outcome == counted["choice"]:
        lines.append(f"Your prediction ({counted['choice']}) matched the measurement.")
    else:
        lines.append(_wrap(f"Your prediction ({counted['choice']}) did not match. That costs "
                           "no points: the point was to commit first and let the run decide.",
                           ""))
    text = unseal(ex.meta["explanation_sealed"], ex.id, ex.meta["answer_salt"], outcome) \
        if intended else None
    if text:
        lines += ["Why:", _wrap(text, "  ")]
    elif intended is None:  # a release: no sealed text, the chapter explains it
        lines.append(_wrap(f"Why: the chapter page explains this outcome in the folds marked "
                           f"{ex.id}, after the question (python -m site_render build, then "
                           "open build/site/index.html); open them now.", ""))
    else:
        lines.append(_wrap("This is not the outcome the exercise was written for, so its "
                           "explanation is withheld; tell your instructor (with the numbers "
                           "above).", ""))
    return lines


def counted_prediction(state: PredictionState) -> dict:
    """The prediction that counts: the last one committed before any check showed an outcome.
    One made after that (`predict --again` once the answer was seen) is recorded, not
    counted."""
    checks = state.checks
    first_check = checks[0]["time_ns"] if checks else None
    before = [p for p in state.predictions if first_check is None or p["time_ns"] < first_check]
    return before[-1] if before else state.predictions[0]


def _extra(state: PredictionState, latest: dict, record: dict) -> dict:
    """What the instructor gets (Gradescope extra_data): the counted prediction (before any
    outcome was shown), right or wrong; the first and the latest."""
    predictions, outcome = state.predictions, record["outcome"]
    counted = counted_prediction(state)
    return {
        "prediction": counted["choice"], "predicted_at": counted["time"],
        "latest_prediction": latest["choice"],
        "first_prediction": predictions[0]["choice"],
        "predictions": [p["choice"] for p in predictions],
        "revised_after_result": latest["hash"] != counted["hash"],
        "outcome": outcome, "holding": record["holding"], "correct": outcome == counted["choice"],
        "first_correct": outcome == predictions[0]["choice"],
        "outcome_is_intended": record["outcome_is_intended"],
        "numbers": record["numbers"], "runs": record["runs"],
    }


def recorded_result(exercise, *, state_root: str | os.PathLike | None = None,
                    outputs_root: str | os.PathLike | None = None,
                    own_runs: Callable[[dict], dict[str, RunEvidence]] | None = None
                    ) -> ExerciseResult:
    """Grade a submitted record (batch grading; nothing of the submission is run): complete
    when a check settled the prediction that counts (or the latest) with runs that started
    after it; a revision made after an outcome was shown is recorded and costs nothing.

    `own_runs(RUNS)` gives the grader's own runs of the exercise's RUNS (graders.predict.
    rerun's, what grade-dir and the Gradescope runner pass; asked only for a record a check
    settled): the outcome and whether the prediction was right are decided on them, and a
    record whose claims disagree with them (its outcome, the metrics handed in under
    `outputs_root`) is not complete ("claimed run disagrees"). Without it the record is read
    as it is (self-reported): each recorded metrics SHA-256 is compared with the file under
    `outputs_root` (extra_data `metrics_verified`)."""
    committed = _committed(exercise, state_root)
    if isinstance(committed, ExerciseResult):
        return committed
    ex, state, latest = committed
    counted = counted_prediction(state)
    # a check that settled the prediction that counts (or the latest) completes the exercise;
    # a revision made after that outcome is recorded and never costs the point
    record = None
    for check in state.checks:
        target = counted if check.get("prediction_hash") == counted["hash"] else \
            latest if check.get("prediction_hash") == latest["hash"] else None
        runs = check.get("runs")
        if target is not None and isinstance(runs, dict) and set(runs) == set(ex.runs) \
                and all(isinstance(r, dict) and isinstance(r.get("started_ns"), int)
                        and r["started_ns"] >= target["time_ns"] for r in runs.values()):
            record = check
    runs = record.get("runs") if record else None
    if record is None:
        return _result(ex, "predicted", f"Prediction {latest['choice']} is committed; no check "
                       "settled it with runs started after it.", {"prediction": latest["choice"]},
                       ex.check_command())
    revised = "" if counted["hash"] == latest["hash"] else \
        f" (then changed to {latest['choice']} after an outcome was shown: not counted)"
    if own_runs is not None:
        return _settled_on_own_runs(ex, state, latest, record, own_runs, outputs_root, revised)
    verified = None
    if outputs_root is not None:
        found = {}
        for name, run in runs.items():
            path = Path(outputs_root) / ex.id / name / "metrics.json"
            if path.is_file():
                found[name] = hashlib.sha256(path.read_bytes()).hexdigest() == run.get(
                    "metrics_sha256")
        verified = all(found.values()) if len(found) == len(runs) else (
            False if not all(found.values()) else None)
    extra = _extra(state, latest, record) | {"metrics_verified": verified,
                                             "self_reported": True}
    if ex.keyed:  # the harness's own key decides, not what the learner's copy recorded
        extra["outcome_is_intended"] = ex.intended(record.get("outcome"))
    message = (f"Prediction {counted['choice']} committed {counted['time']}{revised}, settled "
               f"by the check of {record['time']}: outcome {record.get('outcome') or 'none'} "
               f"({'matched' if record.get('outcome') == counted['choice'] else 'did not match'})."
               "\nThis record is self-reported: it is the learner's own file, read as it was "
               "submitted (nothing was re-run).")
    return _result(ex, "checked", message, extra)


def _settled_on_own_runs(ex: PredictExercise, state: PredictionState, latest: dict,
                         record: dict, own_runs: Callable[[dict], dict[str, RunEvidence]],
                         outputs_root, revised: str) -> ExerciseResult:
    """recorded_result's verdict on the grader's own runs (see graders.predict.rerun)."""
    from graders.predict import rerun
    counted = counted_prediction(state)
    try:
        own = own_runs(ex.runs)
    except (RunProblem, OSError) as err:  # the grading setup's problem, said as such
        return _result(ex, "error", f"The grader could not make its own run of {ex.id}'s "
                       f"configuration, on which a record is judged ({err}). This is a problem "
                       "of the grading setup, not of your work.", {"error": "grader run failed"})
    submitted = rerun.submitted_metrics(outputs_root, ex.id, list(own))
    try:
        seen = rerun.compare(ex, record, own, submitted)
    except (KeyError, TypeError, ValueError, ExerciseDefinitionError) as err:
        return _result(ex, "error", f"the exercise's predicates could not read the grader's own "
                       f"run ({err!r})", {"error": "predicate failed"})
    metrics = {name: ev.metrics for name, ev in own.items()}
    numbers = measured_numbers(ex, metrics)
    claimed = {"outcome": record.get("outcome"), "numbers": record.get("numbers"),
               "runs": record.get("runs")}
    mine = {**record, "outcome": seen.outcome, "holding": seen.holding,
            "outcome_is_intended": ex.intended(seen.outcome), "numbers": numbers,
            "runs": {name: ev.record() for name, ev in own.items()}}
    extra = _extra(state, latest, mine) | {
        "metrics_verified": seen.verified, "self_reported": True,
        "self_reported_part": "that the prediction was committed before the run was seen",
        "run_verdict": seen.verdict, "claimed_run_disagrees": bool(seen.disagreements),
        "disagreements": seen.disagreements, "claimed": claimed,
        "graded_on": "the grader's own run"}
    width = max(len(label) for label, _, _ in ex.numbers)
    right = "matched" if seen.outcome == counted["choice"] else "did not match"
    lines = [f"Prediction {counted['choice']} committed {counted['time']}{revised}; the "
             f"record's check of {record['time']} claims outcome "
             f"{record.get('outcome') or 'none'}.",
             "The grader ran the exercise's runs itself (the same configuration, the reference "
             "program) and measured:"]
    lines += [f"  {label:<{width}}  {_number_text(metrics[run][key])}"
              for label, run, key in ex.numbers]
    lines.append(f"Outcome on the grader's run: {seen.outcome or 'none (no single choice)'}; "
                 f"your prediction ({counted['choice']}) {right}.")
    lines += [f"Note: {note}." for note in seen.notes]
    if seen.disagreements:
        lines.append(f"{rerun.DISAGREES.capitalize()}:")
        lines += [f"  - {d}." for d in seen.disagreements]
        lines.append(rerun.SELF_REPORTED)
        return _result(ex, "predicted", "\n".join(lines), extra,
                       f"delete outputs/exercises/{ex.id}/, run {ex.check_command()}, and hand "
                       "in the record it writes")
    lines.append(f"The record's claims agree with the grader's run. {rerun.SELF_REPORTED}")
    return _result(ex, "checked", "\n".join(lines), extra)
