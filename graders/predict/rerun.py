"""The grader's own runs of a prediction record's configuration, and the record judged on them.

A record (`predictions/EX.json`) is the learner's file: it says a prediction was committed,
then a check ran the exercise's runs and measured an outcome; the metrics files handed in
beside it are the learner's files too, and a hash the record holds proves only that those two
files agree with each other. The runs themselves are the reference program at the exercise's
own configuration, deterministic and a few seconds each, so the grader makes them itself
(`runs.stored_runs`: once per configuration and reference code, kept in the run store, so a
class costs one run per configuration, not one per learner) and decides the outcome, and
whether the prediction was right, with the exercise's own predicates on its own metrics.

What the record claims is then compared with that run (`compare`):
- the outcome its check recorded;
- each metrics file handed in: one whose SHA-256 is not the one the check recorded was changed
  after the check, and counts against the record when its numbers are not the grader's (a
  run made again, with the same numbers, only changes the file's time stamps);
- the outcome the exercise's predicates give on the handed-in metrics, when their numbers are
  not the grader's (a hand-made file whose hash was put in the record by hand).
A claim that disagrees is reported ("claimed run disagrees") and the exercise is not complete.

Nothing of the submission goes into the grader's run: its arguments are the harness's own
exercise file's RUNS, its code the harness's own reference; the handed-in JSON is only parsed
here and, for the predicates, handed to the exercise's rules in their evaluator child.

What stays self-reported: the order of events. That the prediction was committed before the
learner saw an outcome rests on the record's times, which the learner's own clock wrote.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

from graders.predict.runs import REQUIRED_METRICS, RunEvidence, stored_runs

DISAGREES = "claimed run disagrees"
AGREES = "claimed run agrees"
SELF_REPORTED = ("Self-reported: that the prediction was committed before the outcome was "
                 "seen (the record's times are the learner's own clock). The outcome and "
                 "whether the prediction was right come from the grader's own run.")
METRICS_LIMIT = 5_000_000     # bytes of one handed-in metrics.json that are read


def own_runs(runs: dict[str, dict]) -> dict[str, RunEvidence]:
    """The grader's own finished run of each of an exercise's RUNS (from the run store, made
    now when it is not there). RunProblem when the reference cannot run."""
    return stored_runs(runs)


_OUTCOMES: dict[str, tuple[str | None, list[str]]] = {}


def outcome_of(ex: Any, metrics: dict) -> tuple[str | None, list[str]]:
    """measured_outcome, once per (exercise file, measurement): a class's records all meet
    the same grader's run, so its predicates run once per exercise, and their evaluator child
    is closed right after (no torch-importing child is kept open beside the ones grading
    code). The answer is kept in the run store too (`outcomes/`, beside the runs it was
    measured on), so the Gradescope image's setup.sh measures it once for every submission."""
    from graders.predict.exercise import measured_outcome
    from graders.predict.runs import store_dir
    data = ex.definition.data if ex.definition is not None else b""
    key = hashlib.sha256(data + b"\0" + json.dumps(
        metrics, sort_keys=True, default=str).encode("utf-8")).hexdigest()
    if key in _OUTCOMES:
        outcome, holding = _OUTCOMES[key]
        return outcome, list(holding)
    kept = store_dir() / "outcomes" / f"{key[:32]}.json"
    try:
        known = json.loads(kept.read_text(encoding="utf-8"))
        if known.get("key") == key and isinstance(known.get("holding"), list):
            _OUTCOMES[key] = (known["outcome"], known["holding"])
            return known["outcome"], list(known["holding"])
    except (OSError, ValueError, AttributeError):
        pass   # not measured yet (or an unreadable file): measured now
    try:
        outcome, holding = measured_outcome(ex, metrics)
    finally:
        if ex.definition is not None:
            ex.definition.close()
    _OUTCOMES[key] = (outcome, list(holding))
    try:
        from reference.atomic import write_json_atomic
        kept.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(kept, {"key": key, "outcome": outcome, "holding": list(holding)})
    except OSError:
        pass   # a read-only store: measured again next time, nothing lost
    return outcome, list(holding)


def _close(a: Any, b: Any) -> bool:
    """Two measured values are the same number (a float written and read back, an int)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def same_numbers(claimed: Any, own: dict) -> bool:
    """Whether a handed-in metrics dict measured what the grader's run measured (the numbers
    predicates read, and the configuration; the provenance, times included, is not compared)."""
    if not isinstance(claimed, dict):
        return False
    keys = [k for k in own if k != "provenance"] or list(REQUIRED_METRICS)
    return all(k in claimed and _close(claimed[k], own[k]) for k in keys)


@dataclasses.dataclass
class Comparison:
    """What the grader's run says of a record's claims."""
    outcome: str | None                      # the grader's outcome
    holding: list[str]
    disagreements: list[str]                 # each one a sentence; empty when the claims agree
    notes: list[str]                         # what differs without counting against the record
    verified: bool | None                    # the handed-in metrics: all agree, one does not, none

    @property
    def verdict(self) -> str:
        return DISAGREES if self.disagreements else AGREES


def compare(ex: Any, record: dict, own: dict[str, RunEvidence],
            submitted: dict[str, bytes | None], shown: str = "outputs/exercises") -> Comparison:
    """The record's check `record` and the metrics files handed in (`submitted`: run name ->
    the file's bytes, None when absent) against the grader's runs `own`. `ex` is the loaded
    PredictExercise; its predicates decide outcomes (outcome_of)."""
    metrics = {name: ev.metrics for name, ev in own.items()}
    outcome, holding = outcome_of(ex, metrics)
    disagreements, notes = [], []
    claimed = record.get("outcome")
    if claimed != outcome:
        disagreements.append(f"the record says its check measured outcome {claimed or 'none'}; "
                             f"the grader's own run of the same configuration measures "
                             f"{outcome or 'none'}")
    runs = record.get("runs") if isinstance(record.get("runs"), dict) else {}
    handed, edited = _handed_in(ex, own, submitted, runs, shown, disagreements, notes)
    if handed and len(handed) == len(own) and not all(
            same_numbers(handed[n], own[n].metrics) for n in own):
        # numbers other than the grader's: what do the exercise's own rules make of them?
        try:
            theirs, _ = outcome_of(ex, handed)
        except Exception as err:  # a hand-made file the rules cannot read: a verdict
            disagreements.append(f"the exercise's predicates cannot read the handed-in metrics "
                                 f"({type(err).__name__}: {err})")
        else:
            if theirs != outcome or theirs != claimed:
                disagreements.append(f"the exercise's predicates on the handed-in metrics give "
                                     f"outcome {theirs or 'none'}, the record claims "
                                     f"{claimed or 'none'} and the grader's own run gives "
                                     f"{outcome or 'none'}")
            else:
                notes.append("the handed-in metrics are not the grader's run's numbers, but "
                             "they give the same outcome (another machine's floating point)")
    present = [n for n in own if submitted.get(n) is not None]
    # True: every run's file handed in, each the one the check recorded, nothing disagrees
    verified = None if not present else (
        len(present) == len(own) and not edited and not disagreements)
    return Comparison(outcome, holding, disagreements, notes, verified)


def _handed_in(ex: Any, own: dict[str, RunEvidence], submitted: dict[str, bytes | None],
               runs: dict, shown: str, disagreements: list[str], notes: list[str]
               ) -> tuple[dict[str, Any], list[str]]:
    """The handed-in metrics files read ({run: values}) and the runs whose file is not the one
    the check recorded; what they say against the record goes into `disagreements`, what
    does not count against it into `notes`."""
    handed: dict[str, Any] = {}
    edited = []
    for name in own:
        data = submitted.get(name)
        if data is None:
            continue
        where = f"{shown}/{ex.id}/{name}/metrics.json"
        try:
            values = json.loads(data.decode("utf-8"))
        except (ValueError, RecursionError):
            disagreements.append(f"{where} is not valid JSON")
            continue
        handed[name] = values
        recorded = runs.get(name, {}).get("metrics_sha256") if isinstance(runs.get(name), dict) \
            else None
        if hashlib.sha256(data).hexdigest() == recorded:
            continue
        edited.append(name)
        if same_numbers(values, own[name].metrics):
            notes.append(f"{where} is not the file the check recorded (another SHA-256), but it "
                         "measures what the grader's run measures (a run made again): not held "
                         "against the record")
        else:
            disagreements.append(f"{where} was changed after the check (its SHA-256 is not the "
                                 "one the check recorded) and its numbers are not the grader's "
                                 "run's")
    return handed, edited


def submitted_metrics(outputs_root: Path | None, exercise_id: str,
                      names: list[str]) -> dict[str, bytes | None]:
    """The handed-in metrics file of each run (bytes, or None when absent) under
    `outputs_root/EX/RUN/metrics.json` (a private copy intake made)."""
    found: dict[str, bytes | None] = {}
    for name in names:
        path = None if outputs_root is None else \
            Path(outputs_root) / exercise_id / name / "metrics.json"
        found[name] = path.read_bytes()[:METRICS_LIMIT] \
            if path is not None and path.is_file() and not path.is_symlink() else None
    return found


def warm(root: Path | None = None, say: Any = print) -> int:
    """Make the grader's own run of every predict exercise's configuration now (what the
    Gradescope bundle's setup.sh runs once, while the image is built: each submission then
    finds them in the run store instead of making them). 0 made or found, 1 on failure."""
    from graders.metadata import ROOT, find_exercises
    from graders.predict.definition import ExerciseDefinitionError
    from graders.predict.exercise import load_exercise
    from graders.predict.runs import RunProblem, store_dir
    for exercise in find_exercises(root or ROOT):
        if exercise.kind != "predict":
            continue
        ex = load_exercise(exercise)
        try:
            runs = own_runs(ex.runs)
            outcome_of(ex, {name: ev.metrics for name, ev in runs.items()})
        except (RunProblem, ValueError, ExerciseDefinitionError) as err:  # a rule that raised
            say(f"{exercise.id}: the grader's own run failed: {err}")
            return 1
        say(f"{exercise.id}: the grader's own runs ({', '.join(runs)}) are in {store_dir()}")
    return 0
