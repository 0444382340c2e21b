"""A submission's prediction record graded as handed in (grade-dir and the Gradescope runner,
through intake.py): judged on the grader's own runs of the exercise's configuration
(graders.predict.rerun), never on numbers the submission supplies alone."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

from graders.predict import counted_prediction, extra_data, predict_result, read_committed
from graders.predict.definition import (
    ExerciseDefinitionError,
)
from graders.predict.exercise import PredictExercise, measured_numbers, number_text
from graders.predict.runs import (
    RunEvidence,
    RunProblem,
)
from graders.predict.state import (
    PredictionState,
)
from graders.results import ExerciseResult


def recorded_result(exercise, *, state_root: str | os.PathLike | None = None,
                    outputs_root: str | os.PathLike | None = None,
                    own_runs: Callable[[dict], dict[str, RunEvidence]] | None = None
                    ) -> ExerciseResult:
    """Grade a submitted record (batch grading; nothing of the submission is run): complete
    when a check settled the prediction that counts (or the latest) with runs that started
    after it; a revision made after an outcome was shown is recorded and costs nothing.

    `own_runs(RUNS)`: the grader's own runs of the exercise's RUNS (graders.predict.rerun's,
    as grade-dir and the Gradescope runner pass; asked only for a record a check settled).
    The outcome and whether the prediction was right are decided on them, and a record whose
    claims (its outcome, the metrics handed in under `outputs_root`) disagree with them is
    not complete ("claimed run disagrees"). Without it the record is read as it is: each
    recorded metrics SHA-256 is compared with the file under `outputs_root`."""
    committed = read_committed(exercise, state_root)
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
        return predict_result(
            ex, "predicted", f"Prediction {latest['choice']} is committed; no check settled it "
                             "with runs started after it.", {"prediction": latest["choice"]},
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
    extra = extra_data(state, latest, record) | {"metrics_verified": verified,
                                             "self_reported": True}
    if ex.keyed:  # the harness's own key decides, not what the learner's copy recorded
        extra["outcome_is_intended"] = ex.intended(record.get("outcome"))
    message = (f"Prediction {counted['choice']} committed {counted['time']}{revised}, settled "
               f"by the check of {record['time']}: outcome {record.get('outcome') or 'none'} "
               f"({'matched' if record.get('outcome') == counted['choice'] else 'did not match'})."
               "\nThis record is self-reported: it is the learner's own file, read as it was "
               "submitted (nothing was re-run).")
    return predict_result(ex, "checked", message, extra)


def _settled_on_own_runs(ex: PredictExercise, state: PredictionState, latest: dict,
                         record: dict, own_runs: Callable[[dict], dict[str, RunEvidence]],
                         outputs_root, revised: str) -> ExerciseResult:
    """recorded_result's verdict on the grader's own runs (see graders.predict.rerun)."""
    from graders.predict import rerun
    counted = counted_prediction(state)
    try:
        own = own_runs(ex.runs)
    except (RunProblem, OSError) as err:  # the grading setup's problem, said as such
        return predict_result(ex, "error", f"The grader could not make its own run of {ex.id}'s "
                       f"configuration, on which a record is judged ({err}). This is a problem "
                       "of the grading setup, not of your work.", {"error": "grader run failed"})
    submitted = rerun.submitted_metrics(outputs_root, ex.id, list(own))
    try:
        seen = rerun.compare(ex, record, own, submitted)
    except (KeyError, TypeError, ValueError, ExerciseDefinitionError) as err:
        return predict_result(
            ex, "error", f"the exercise's predicates could not read the grader's own "
                         f"run ({err!r})", {"error": "predicate failed"})
    metrics = {name: ev.metrics for name, ev in own.items()}
    numbers = measured_numbers(ex, metrics)
    claimed = {"outcome": record.get("outcome"), "numbers": record.get("numbers"),
               "runs": record.get("runs")}
    mine = {**record, "outcome": seen.outcome, "holding": seen.holding,
            "outcome_is_intended": ex.intended(seen.outcome), "numbers": numbers,
            "runs": {name: ev.record() for name, ev in own.items()}}
    extra = extra_data(state, latest, mine) | {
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
    lines += [f"  {label:<{width}}  {number_text(metrics[run][key])}"
              for label, run, key in ex.numbers]
    lines.append(f"Outcome on the grader's run: {seen.outcome or 'none (no single choice)'}; "
                 f"your prediction ({counted['choice']}) {right}.")
    lines += [f"Note: {note}." for note in seen.notes]
    if seen.disagreements:
        lines.append(f"{rerun.DISAGREES.capitalize()}:")
        lines += [f"  - {d}." for d in seen.disagreements]
        lines.append(rerun.SELF_REPORTED)
        return predict_result(ex, "predicted", "\n".join(lines), extra,
                       f"delete outputs/exercises/{ex.id}/, run {ex.check_command()}, and hand "
                       "in the record it writes")
    lines.append(f"The record's claims agree with the grader's run. {rerun.SELF_REPORTED}")
    return predict_result(ex, "checked", "\n".join(lines), extra)

