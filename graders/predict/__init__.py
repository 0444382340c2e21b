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
text: see `graders.predict.keys`. A learner release (`graders.authoring.release`) holds no key
at all: there the outcome comes from the predicates on the measured run alone, and the
explanation is the page's.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from graders.predict.definition import ExerciseDefinitionError
from graders.predict.exercise import (
    LOAD_ERRORS,
    PredictExercise,
    load_exercise,
    measured_numbers,
    measured_outcome,
    number_text,
    question_text,
    wrap,
)
from graders.predict.keys import unseal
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


# --- results ----------------------------------------------------------------------------------
def predict_result(ex: PredictExercise, state: str, message: str, extra: dict | None = None,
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
    return predict_result(ex, "not_attempted", "Not attempted: predict first, then check. "
                   + question_text(ex), {"prediction": None}, ex.predict_command())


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
        print(wrap(f"An outcome was shown already (your check of {shown}), so {letter} is "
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


def read_committed(exercise, state_root) -> ExerciseResult | tuple:
    """(exercise, state, latest prediction), or the result that ends grading before a run:
    an unknown exercise, a broken record, or no prediction yet."""
    try:
        ex = load_exercise(exercise)
    except LOAD_ERRORS as err:
        return _error(exercise, f"error: {err}")
    try:
        state = _load_record(ex.id, state_root)
    except PredictStateError as err:
        return predict_result(ex, "error", str(err), {"error": "broken prediction record"})
    latest = state.latest_prediction if state else None
    if latest is None:
        return _not_attempted(ex)
    bad = [p.get("choice") for p in state.predictions if p.get("choice") not in ex.choices]
    if bad:  # a hand-made record: only the exercise's own letters can be predicted
        return predict_result(
            ex, "error", f"the prediction record holds the choice {bad[0]!r}, which "
                         f"is not one of {', '.join(ex.choices)}: it was not made by "
                         f"`python -m graders predict`", {"error": "unknown choice"})
    return ex, state, latest


def grade_predict(exercise, *, run: bool = True,
                  state_root: str | os.PathLike | None = None,
                  outputs_root: str | os.PathLike | None = None) -> ExerciseResult:
    """Grade one predict-then-run exercise (see the module docstring). With run=False the
    reference is never launched: only existing runs count (batch grading, tests)."""
    committed = read_committed(exercise, state_root)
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
        return predict_result(ex, "error", f"cannot read the reference program ({err})",
                       {"error": "reference missing"})
    evidence, problems = _settling_runs(ex, dirs, target, code_sha)
    ran_now: dict[str, str] = {}  # run name -> why an earlier run could not be used
    if problems and run:
        try:
            launch({n: ex.runs[n] for n in problems}, dirs)
        except RunProblem as err:
            return predict_result(ex, "error", str(err), {"error": "the experiment failed"})
        ran_now = {name: p.kind for name, p in problems.items()}
        fresh, problems = _settling_runs(ex, {n: dirs[n] for n in ran_now}, target, code_sha)
        evidence |= fresh
    if problems:
        text = "\n".join(f"- {name}: {p}" for name, p in problems.items())
        if run:  # we just made these runs and they still do not pass: the environment is broken
            return predict_result(
                ex, "error", f"The experiment ran but its output cannot be used:\n"
                             f"{text}", {"error": "unusable metrics"})
        return predict_result(ex, "predicted",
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
        return predict_result(ex, "error", f"a predicate could not read the metrics ({err!r})",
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
            return predict_result(ex, "error", f"cannot record the check in {state.path}: {err}",
                           {"error": "state not writable"})

    lines = _runs_lines(ex, state, latest, evidence, ran_now, metrics)
    lines += _outcome_lines(ex, state, latest, outcome, holding, intended)
    lines.append("Complete: a prediction was committed before a real run.")
    return predict_result(ex, "checked", "\n".join(lines), extra_data(state, latest, record))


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
    lines += [f"  {label:<{width}}  {number_text(metrics[run][key])}"
              for label, run, key in ex.numbers]
    return lines


def _outcome_lines(ex: PredictExercise, state: PredictionState, latest: dict,
                   outcome: str | None, holding: list[str], intended: bool | None) -> list[str]:
    """The outcome, whether the prediction that counts matched it, and why it happened."""
    if outcome is None:
        which = ", ".join(holding) if holding else "none"
        return [wrap(f"Outcome: the measurement matches no single choice (holding: {which}). "
                      "That is the harness's problem, not yours: tell your instructor.", "")]
    lines = [wrap(f"Outcome: {outcome} — {ex.choices[outcome]}", "", "  ")]
    rule = (ex.predicates[outcome].__doc__ or "").strip()
    if rule:
        lines.append(wrap(f"(it held because {rule})", "  "))
    counted = counted_prediction(state)
    if counted["hash"] != latest["hash"]:
        lines.append(wrap(f"Your prediction {latest['choice']} was made after an outcome had "
                           f"been shown, so it is recorded but does not count; the one that "
                           f"counts is {counted['choice']}, committed before.", ""))
    if outcome == counted["choice"]:
        lines.append(f"Your prediction ({counted['choice']}) matched the measurement.")
    else:
        lines.append(wrap(f"Your prediction ({counted['choice']}) did not match. That costs "
                           "no points: the point was to commit first and let the run decide.",
                           ""))
    text = unseal(ex.meta["explanation_sealed"], ex.id, ex.meta["answer_salt"], outcome) \
        if intended else None
    if text:
        lines += ["Why:", wrap(text, "  ")]
    elif intended is None:  # a release: no sealed text, the chapter explains it
        lines.append(wrap(f"Why: the chapter page explains this outcome in the folds marked "
                           f"{ex.id}, after the question (python -m site_render build, then "
                           "open build/site/index.html); open them now.", ""))
    else:
        lines.append(wrap("This is not the outcome the exercise was written for, so its "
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


def extra_data(state: PredictionState, latest: dict, record: dict) -> dict:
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

