"""Predict-then-run exercises (ex1, ex2): state, commitments, predicates, answer keys, bad input,
the authoring check on the reference at seeds 0-4, and one real predict -> check per exercise."""

from __future__ import annotations

import ast
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from graders.authoring.predict_claims import false_claims, reference_outcomes
from graders.predict import grade_predict, predict, predict_status
from graders.predict.exercise import load_exercise, measured_outcome
from graders.predict.keys import answer_digest, is_intended, seal, unseal
from graders.predict.recorded import recorded_result
from graders.predict.runs import reference_sha256
from graders.predict.state import PredictStateError, load_state, new_state, save_state, state_path
from tests import ROOT

EX1 = load_exercise("ex1")
EX2 = load_exercise("ex2")
EXERCISES = {"ex1": EX1, "ex2": EX2}


@pytest.fixture
def roots(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Private state and output folders (also through the environment, for any subprocess)."""
    state, outputs = tmp_path / "z2r", tmp_path / "outputs"
    monkeypatch.setenv("Z2R_STATE_DIR", str(state))
    monkeypatch.setenv("Z2R_EXERCISE_OUTPUTS", str(outputs))
    return {"state_root": state, "outputs_root": outputs}


def toy(diff_modes=8, diff_radius=0.98, diff_hit=0.96, reg_modes=0, reg_radius=0.04,
        reg_hit=0.0, loss=0.32) -> dict:
    """Synthetic toy metrics, shaped like reference/diffusion.py's metrics.json."""
    return {"toy_diffusion_modes_covered": diff_modes, "toy_diffusion_mean_radius": diff_radius,
            "toy_diffusion_ring_hit": diff_hit, "toy_regress_modes_covered": reg_modes,
            "toy_regress_mean_radius": reg_radius, "toy_regress_ring_hit": reg_hit,
            "toy_final_loss": loss}


def intended(ex) -> str:
    found = [c for c in ex.choices if is_intended(ex.meta, c)]
    assert len(found) == 1, f"{ex.id}: the answer hash must match exactly one choice"
    return found[0]


def write_run(directory: Path, spec: dict, metrics: dict, *, mtime_ns: int | None = None,
              wall_time_s: float = 1.0, code_sha256: str | None = None) -> Path:
    """A metrics.json as a learner's own run of the reference would leave it (no run.json)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "metrics.json"
    body = {"config": dict(spec["config"]), **metrics,
            "provenance": {"code_sha256": code_sha256 or reference_sha256(),
                           "wall_time_s": wall_time_s}}
    path.write_text(json.dumps(body))
    if mtime_ns is not None:
        os.utime(path, ns=(mtime_ns, mtime_ns))
    return path


def holding(ex, metrics: dict) -> list[str]:
    return measured_outcome(ex, metrics)[1]


# --- predicates on synthetic metrics ---------------------------------------------------------
@pytest.mark.child
@pytest.mark.parametrize("metrics, expected", [
    (toy(), ["B"]),                                             # the reference's signature
    (toy(reg_modes=8, reg_radius=1.0, reg_hit=0.9), ["A"]),     # the objective doesn't matter
    (toy(diff_modes=5, diff_hit=0.4, reg_modes=7, reg_radius=0.9), ["C"]),
    (toy(diff_modes=7, reg_modes=8, reg_radius=1.0), ["C"]),    # both high, regression more
    (toy(diff_radius=0.7), []),                                 # diffusion off the ring: gap
    (toy(reg_modes=1, reg_radius=0.5), []),                     # regression not at the centre
    (toy(diff_hit=0.3), []),                                    # a blob touching every sector
])
def test_ex1_predicates(metrics: dict, expected: list[str]) -> None:
    assert holding(EX1, {"toy": metrics}) == expected


@pytest.mark.child
@pytest.mark.parametrize("full_hit, few_hit, expected", [
    (0.96, 0.40, ["A"]), (0.96, 0.75, ["A"]), (0.96, 0.95, ["B"]), (0.90, 0.94, ["B"]),
    (0.80, 0.90, ["C"]), (0.80, 0.86, ["C"]), (0.96, 0.85, []),  # a modest drop: no choice
])
def test_ex2_predicates(full_hit: float, few_hit: float, expected: list[str]) -> None:
    metrics = {"full": toy(diff_hit=full_hit), "few_steps": toy(diff_hit=few_hit, loss=0.16)}
    assert holding(EX2, metrics) == expected


metric_values = st.fixed_dictionaries({
    "toy_diffusion_modes_covered": st.integers(0, 8),
    "toy_regress_modes_covered": st.integers(0, 8),
    "toy_diffusion_mean_radius": st.floats(0, 3), "toy_regress_mean_radius": st.floats(0, 3),
    "toy_diffusion_ring_hit": st.floats(0, 1), "toy_regress_ring_hit": st.floats(0, 1),
    "toy_final_loss": st.floats(0, 2)})


# no deadline: the predicates run in an evaluator child, whose first answer waits for its start
@pytest.mark.child
@settings(max_examples=300, derandomize=True, database=None, deadline=None)
@given(a=metric_values, b=metric_values)
def test_at_most_one_predicate_holds(a: dict, b: dict) -> None:
    """Disjoint by construction: no measurement can make two choices true at once."""
    assert len(holding(EX1, {"toy": a})) <= 1
    assert len(holding(EX2, {"full": a, "few_steps": b})) <= 1


# --- answer keys -------------------------------------------------------------------------------
def test_seal_round_trip_and_wrong_key() -> None:
    blob = seal("why it happens", "exT", "salt", "B")
    assert unseal(blob, "exT", "salt", "B") == "why it happens"
    assert unseal(blob, "exT", "salt", "A") is None
    assert unseal(blob, "exU", "salt", "B") is None
    assert unseal("not base64!", "exT", "salt", "B") is None
    assert answer_digest("exT", "s", "A") != answer_digest("exT", "s", "B")


@pytest.mark.parametrize("ex", [EX1, EX2], ids=["ex1", "ex2"])
def test_no_plain_answer_in_the_exercise_file(ex) -> None:
    source = ex.path.read_text()
    # The metadata is a literal: the graders (and the page) read it without running the file.
    tree = ast.parse(source)
    literal = next(node.value for node in tree.body if isinstance(node, ast.Assign)
                   and any(getattr(t, "id", None) == "EXERCISE" for t in node.targets))
    meta = ast.literal_eval(literal)
    assert meta == ex.meta
    letter = intended(ex)
    # No metadata value is a bare choice letter, and the explanation is only there sealed.
    assert not any(v in ex.choices for v in meta.values() if isinstance(v, str))
    explanation = unseal(meta["explanation_sealed"], ex.id, meta["answer_salt"], letter)
    assert explanation and len(explanation) > 100
    for sentence in explanation.split(". "):
        assert sentence[:40] not in source
    assert all(unseal(meta["explanation_sealed"], ex.id, meta["answer_salt"], c) is None
               for c in ex.choices if c != letter)


# --- state file --------------------------------------------------------------------------------
def test_state_round_trip(tmp_path: Path) -> None:
    state = new_state("ex1", tmp_path)
    state.add_prediction("A", now_ns=1_000)
    state.add_check({"prediction_hash": state.history[0]["hash"], "outcome": "B"}, now_ns=2_000)
    state.add_prediction("B", now_ns=3_000)
    save_state(state)
    again = load_state("ex1", tmp_path)
    assert again is not None
    assert again.history == state.history and again.salt == state.salt
    assert [p["choice"] for p in again.predictions] == ["A", "B"]
    assert again.latest_prediction["choice"] == "B"
    assert load_state("ex2", tmp_path) is None  # no file: no record, not an error


def _edit(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("change", [
    lambda d: d["history"][0].update(choice="C"),          # a letter changed by hand
    lambda d: d["history"][0].update(time_ns=1),           # a commitment moved back in time
    lambda d: d["history"].pop(0),                         # an entry deleted
    lambda d: d.update(schema=99),
    lambda d: d.update(exercise="ex2"),
    lambda d: d["history"].append("junk"),
], ids=["letter", "time", "deleted", "schema", "exercise", "junk"])
def test_hand_edited_state_is_refused_and_kept(tmp_path: Path, change) -> None:
    state = new_state("ex1", tmp_path)
    state.add_prediction("A")
    state.add_prediction("B")
    save_state(state)
    path = state_path("ex1", tmp_path)
    _edit(path, change)
    edited = path.read_bytes()
    with pytest.raises(PredictStateError) as err:
        load_state("ex1", tmp_path)
    assert str(path) in str(err.value) and "copy was saved" in str(err.value)
    assert path.read_bytes() == edited  # left in place, untouched
    backups = list(path.parent.glob("ex1.json.broken-*"))
    assert len(backups) == 1 and backups[0].read_bytes() == edited


@pytest.mark.parametrize("content", ["{ not json", "[" * 100_000, '{"schema": ' + "9" * 5000 + "}"],
                         ids=["truncated", "nested-100k-deep", "5000-digit-number"])
def test_corrupt_state_file_exits_2_and_is_kept(roots: dict, capsys, content: str) -> None:
    path = state_path("ex1", roots["state_root"])
    path.parent.mkdir(parents=True)
    path.write_text(content)
    assert predict("ex1", "A", **roots) == 2
    assert "not a valid prediction record" in capsys.readouterr().err
    assert path.read_text() == content
    result = grade_predict("ex1", run=False, **roots)
    assert result.exit_code == 2 and "not JSON" in result.message
    assert predict_status("ex1", state_root=roots["state_root"])[0] == "error"
    assert path.read_text() == content
    assert len(list(path.parent.glob("ex1.json.broken-*"))) == 1


# --- commitments -------------------------------------------------------------------------------
def test_commitment_rules(roots: dict, capsys) -> None:
    assert predict("ex1", "b", **roots) == 0  # letters are case-insensitive
    out = capsys.readouterr().out
    assert "prediction B committed" in out and "python -m graders check ex1" in out
    assert "reference/diffusion.py --toy-only" in out
    record = load_state("ex1", roots["state_root"])
    first = record.predictions[0]
    assert first["choice"] == "B" and len(first["hash"]) == 64 and first["time_ns"] > 0

    assert predict("ex1", "B", **roots) == 0  # the same letter again: nothing new
    assert "already B" in capsys.readouterr().out
    assert len(load_state("ex1", roots["state_root"]).predictions) == 1

    assert predict("ex1", "C", **roots) == 2  # a different letter needs --again
    assert "--again" in capsys.readouterr().err
    assert len(load_state("ex1", roots["state_root"]).predictions) == 1

    assert predict("ex1", "C", again=True, **roots) == 0
    history = load_state("ex1", roots["state_root"]).predictions
    assert [p["choice"] for p in history] == ["B", "C"] and history[0] == first


def test_unknown_choice_and_exercise(roots: dict, capsys) -> None:
    assert predict("ex1", "D", **roots) == 2
    out = capsys.readouterr().err
    assert "'D' is not a choice of ex1" in out and "A, B, C" in out
    assert predict("ex9", "A", **roots) == 2
    out = capsys.readouterr().err
    assert "no exercise 'ex9'" in out and "ex1" in out and "ex2" in out
    assert not state_path("ex1", roots["state_root"]).exists()
    assert grade_predict("ex9", **roots).exit_code == 2


def test_predict_without_a_letter_shows_the_question_and_keeps_nothing(roots: dict,
                                                                         capsys) -> None:
    for ex in (EX1, EX2):
        assert predict(ex, None, **roots) == 2
        out = capsys.readouterr().out
        assert " ".join(ex.meta["prompt"].split())[:60] in " ".join(out.split())
        assert all(f"({c}) " in out for c in ex.choices)
        assert out.rstrip().endswith(f"python -m graders predict {ex.id} A|B|C")
        explanation = unseal(ex.meta["explanation_sealed"], ex.id, ex.meta["answer_salt"],
                             intended(ex))
        assert explanation[:40] not in out
        assert not state_path(ex.id, roots["state_root"]).exists()


def test_check_before_predicting_reveals_nothing(roots: dict) -> None:
    for ex in (EX1, EX2):
        result = grade_predict(ex, **roots)
        assert (result.exit_code, result.state, result.score) == (1, "not_attempted", 0.0)
        assert "predict first" in result.message.lower()
        assert result.next_step == f"python -m graders predict {ex.id} A|B|C"
        assert result.next_step in result.report()
        assert "Outcome" not in result.message and "Measured" not in result.message
        explanation = unseal(ex.meta["explanation_sealed"], ex.id, ex.meta["answer_salt"],
                             intended(ex))
        assert explanation[:40] not in result.message
        assert result.extra_data == {"complete": False, "prediction": None}
        assert predict_status(ex, state_root=roots["state_root"]) == (
            "not_attempted", f"python -m graders predict {ex.id} A|B|C")
    assert not roots["outputs_root"].exists()  # and nothing was run


# --- which runs may settle a prediction --------------------------------------------------------
def _committed(roots: dict, ex, choice: str = "A") -> int:
    assert predict(ex, choice, **roots) == 0
    return load_state(ex.id, roots["state_root"]).latest_prediction["time_ns"]


def test_missing_metrics_name_the_command(roots: dict) -> None:
    _committed(roots, EX2)
    result = grade_predict(EX2, run=False, **roots)
    assert (result.exit_code, result.state) == (1, "predicted")
    assert "no metrics at" in result.message
    assert "reference/diffusion.py --toy-only" in result.message
    assert "--break few_steps" in result.message
    assert predict_status(EX2, state_root=roots["state_root"]) == (
        "predicted", "python -m graders check ex2")


@pytest.mark.parametrize("content, message", [
    ("{ truncated", "not valid JSON"),
    ("[" * 100_000, "not valid JSON"),                       # too deep for the decoder
    ('{"toy_final_loss": ' + "1" * 5000 + "}", "not valid JSON"),  # past int's digit limit
    (json.dumps({"config": {}, "toy_final_loss": 0.3}), "lacks toy_diffusion_mean_radius"),
    (json.dumps({**toy(diff_hit="high"), "provenance": {}}), "lacks toy_diffusion_ring_hit"),
])
def test_corrupt_metrics_name_the_command(roots: dict, content: str, message: str) -> None:
    _committed(roots, EX1)
    directory = roots["outputs_root"] / "ex1" / "toy"
    directory.mkdir(parents=True)
    (directory / "metrics.json").write_text(content)
    result = grade_predict(EX1, run=False, **roots)
    assert result.exit_code == 1 and message in result.message
    assert "reference/diffusion.py --toy-only" in result.message


def test_metrics_older_than_the_prediction_do_not_settle_it(roots: dict) -> None:
    spec, directory = EX1.runs["toy"], roots["outputs_root"] / "ex1" / "toy"
    write_run(directory, spec, toy())
    time.sleep(0.01)
    _committed(roots, EX1)
    result = grade_predict(EX1, run=False, **roots)
    assert result.exit_code == 1 and "before your prediction" in result.message
    # A learner's run that finished after the prediction but started before it: still stale.
    predicted = load_state("ex1", roots["state_root"]).latest_prediction["time_ns"]
    write_run(directory, spec, toy(), mtime_ns=predicted + 2 * 10**9, wall_time_s=5.0)
    assert grade_predict(EX1, run=False, **roots).exit_code == 1


@pytest.mark.parametrize("change, message", [
    ({"config": {"toy_only": True, "seed": 3, "denoising_steps": 50, "model_dim": 64,
                 "break_mode": ""}}, "seed=3 (wanted 0)"),
    ({"code_sha256": "0" * 64}, "another version of reference/diffusion.py"),
])
def test_runs_of_another_configuration_or_code_do_not_count(roots: dict, change: dict,
                                                           message: str) -> None:
    predicted = _committed(roots, EX1)
    spec = dict(EX1.runs["toy"], **{k: v for k, v in change.items() if k == "config"})
    write_run(roots["outputs_root"] / "ex1" / "toy", spec, toy(),
              mtime_ns=predicted + 5 * 10**9, code_sha256=change.get("code_sha256"))
    result = grade_predict(EX1, run=False, **roots)
    assert result.exit_code == 1 and message in result.message


@pytest.mark.child
def test_the_outcome_is_computed_from_the_run(roots: dict) -> None:
    """Numbers where choice C holds are reported as C (no stored letter decides), the
    learner still completes the exercise, and the instructor is told the key disagrees."""
    predicted = _committed(roots, EX1, "C")
    write_run(roots["outputs_root"] / "ex1" / "toy", EX1.runs["toy"],
              toy(diff_modes=3, diff_hit=0.2, reg_modes=6, reg_radius=1.0, reg_hit=0.7),
              mtime_ns=predicted + 5 * 10**9)
    result = grade_predict(EX1, run=False, **roots)
    assert (result.exit_code, result.state, result.score) == (0, "checked", 1.0)
    assert "Outcome: C" in result.message and "matched the measurement" in result.message
    assert "explanation is withheld" in result.message
    extra = result.extra_data
    assert extra["outcome"] == "C" and extra["correct"] and not extra["outcome_is_intended"]
    assert extra["numbers"]["toy.toy_regress_modes_covered"] == 6


@pytest.mark.child
def test_a_prediction_changed_after_the_outcome_never_matches(roots: dict) -> None:
    """Hindsight: predict C, see outcome B, `predict --again B`, check again. The report says
    B came after the outcome and does not count; C is what counts, everywhere."""
    predicted = _committed(roots, EX1, "C")
    write_run(roots["outputs_root"] / "ex1" / "toy", EX1.runs["toy"], toy(),
              mtime_ns=predicted + 5 * 10**9)
    first = grade_predict(EX1, run=False, **roots)
    assert first.extra_data["outcome"] == "B" and not first.extra_data["correct"]
    time.sleep(0.01)
    assert predict(EX1, "B", again=True, **roots) == 0
    latest = load_state(EX1.id, roots["state_root"]).latest_prediction["time_ns"]
    write_run(roots["outputs_root"] / "ex1" / "toy", EX1.runs["toy"], toy(),
              mtime_ns=latest + 5 * 10**9)
    again = grade_predict(EX1, run=False, **roots)
    assert again.state == "checked"
    assert "matched the measurement" not in again.message
    assert "made after an outcome had been shown" in again.message
    assert "Your prediction (C) did not match" in again.message
    extra = again.extra_data
    assert (extra["prediction"], extra["latest_prediction"], extra["correct"],
            extra["revised_after_result"]) == ("C", "B", False, True)
    recorded = recorded_result(EX1, **roots)
    assert recorded.extra_data["prediction"] == "C" and not recorded.extra_data["correct"]
    assert "not counted" in recorded.message and "(did not match)" in recorded.message
    state, note = predict_status(EX1, state_root=roots["state_root"])
    assert state == "checked" and "your prediction: C" in note and "does not count" in note


@pytest.mark.child
def test_recorded_result_grades_from_the_state_alone(roots: dict) -> None:
    """Batch grading reads the record without running: complete only once a check settled the
    latest prediction; the recorded metrics hash is compared with the file when present."""
    assert recorded_result(EX1, **roots).state == "not_attempted"
    predicted = _committed(roots, EX1, "A")
    assert recorded_result(EX1, **roots).state == "predicted"  # committed, never checked
    metrics = write_run(roots["outputs_root"] / "ex1" / "toy", EX1.runs["toy"], toy(),
                        mtime_ns=predicted + 5 * 10**9)
    assert grade_predict(EX1, run=False, **roots).state == "checked"
    recorded = recorded_result(EX1, **roots)
    assert (recorded.state, recorded.exit_code) == ("checked", 0)
    extra = recorded.extra_data
    assert extra["outcome"] == "B" and not extra["correct"] and extra["metrics_verified"]
    assert recorded_result(EX1, state_root=roots["state_root"]).extra_data[
        "metrics_verified"] is None  # no outputs given: nothing to compare
    metrics.write_text(metrics.read_text().replace('"toy_regress_modes_covered": 0',
                                                   '"toy_regress_modes_covered": 5'))
    assert recorded_result(EX1, **roots).extra_data["metrics_verified"] is False
    # a revision after the outcome is recorded and never costs the counted prediction's point
    assert predict(EX1, "B", again=True, **roots) == 0
    revised = recorded_result(EX1, **roots)
    assert (revised.state, revised.score) == ("checked", 1.0)
    assert revised.extra_data["prediction"] == "A"
    assert revised.extra_data["latest_prediction"] == "B"


@pytest.mark.child
def test_a_measurement_matching_no_choice_is_reported_as_such(roots: dict) -> None:
    predicted = _committed(roots, EX2, "B")
    for name, hit in (("full", 0.9), ("few_steps", 0.8)):  # a drop of 0.1: in the gap
        write_run(roots["outputs_root"] / "ex2" / name, EX2.runs[name], toy(diff_hit=hit),
                  mtime_ns=predicted + 5 * 10**9)
    result = grade_predict(EX2, run=False, **roots)
    assert result.exit_code == 0 and "matches no single choice" in result.message
    assert result.extra_data["outcome"] is None and not result.extra_data["correct"]


# --- the real experiment ---------------------------------------------------------------------
@pytest.mark.child
@pytest.mark.parametrize("ex", [EX1, EX2], ids=["ex1", "ex2"])
def test_predict_then_check_end_to_end(roots: dict, ex) -> None:
    """Through the learner's commands, `python -m graders predict`, then `check --json -`."""
    letter = intended(ex)
    wrong = next(c for c in ex.choices if c != letter)
    cli = [sys.executable, "-m", "graders"]  # the environment carries the private folders
    done = subprocess.run([*cli, "predict", ex.id, wrong], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and f"prediction {wrong} committed" in done.stdout, done.stderr
    done = subprocess.run([*cli, "check", ex.id, "--json", "-"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    report = done.stderr  # with --json -, the JSON goes to stdout and the report to stderr
    assert done.returncode == 0, report  # a wrong prediction still completes the exercise
    assert f"Outcome: {letter}" in report and "did not match" in report
    assert "ran just now" in report and "Why:" in report
    results = json.loads(done.stdout)
    assert (results["score"], results["max_score"]) == (1.0, 1.0)
    assert results["tests"][0]["status"] == "passed"
    extra = results["extra_data"][ex.id]
    assert extra["outcome"] == letter and extra["outcome_is_intended"] and not extra["correct"]
    assert extra["prediction"] == wrong and extra["state"] == "checked"
    record = load_state(ex.id, roots["state_root"])
    check = record.checks[-1]
    assert check["prediction_hash"] == record.latest_prediction["hash"]
    for name in ex.runs:  # the record lets an instructor audit the run without re-running it
        directory = roots["outputs_root"] / ex.id / name
        run = check["runs"][name]
        assert run["source"] == "graders"
        assert run["started_ns"] >= record.latest_prediction["time_ns"]
        assert run["metrics_sha256"] == hashlib.sha256(
            (directory / "metrics.json").read_bytes()).hexdigest()
    assert predict_status(ex, state_root=roots["state_root"]) == (
        "checked", f"done (your prediction: {wrong})")
    assert recorded_result(ex, **roots).extra_data["metrics_verified"] is True

    again = grade_predict(ex, **roots)  # a finished run after the prediction is reused
    assert again.exit_code == 0 and "reused" in again.message
    assert "ran just now" not in again.message
    assert len(load_state(ex.id, roots["state_root"]).checks) == 1  # same settlement, one entry

    # revising after the outcome is recorded, not counted, and keeps the exercise complete
    assert predict(ex, letter, again=True, **roots) == 0
    state, note = predict_status(ex, state_root=roots["state_root"])
    assert state == "checked" and f"your prediction: {wrong}" in note and "does not count" in note
    revised = grade_predict(ex, run=False, **roots)
    assert revised.exit_code == 0 and revised.extra_data["prediction"] == wrong
    assert revised.extra_data["revised_after_result"]


@pytest.mark.child
def test_authoring_check_on_the_reference_seeds_0_to_4() -> None:
    """Exactly one choice holds for each exercise on the reference at seeds 0-4, and it is the
    intended one, with the numbers its text states. The runs come from the session's store
    (the draft sweep makes the same ones), as the promotion gate takes them."""
    table = []
    for ex in (EX1, EX2):
        for outcome in reference_outcomes(ex, list(range(5))):
            seed, metrics, found = outcome.seed, outcome.metrics, outcome.holding
            table.append((seed, ex.id, outcome.outcome,
                          {f"{r}.{k}": round(metrics[r][k], 3) for _, r, k in ex.numbers}))
            assert found == [intended(ex)], f"{ex.id} seed {seed}: {found} hold on {metrics}"
            # the right letter's reason: the numbers its text states hold too
            assert ex.claims.get(found[0]), f"{ex.id}: no CLAIMS for the right choice"
            wrong = false_claims(ex, found[0], metrics)
            assert not wrong, f"{ex.id} seed {seed}: choice {found[0]} says {wrong}"
    print("\nauthoring check (seed, exercise, outcome, numbers):")
    for row in table:
        print(*row)


def test_a_running_experiment_says_what_runs_and_for_how_long() -> None:
    import io

    from graders.predict.runs import _wait_with_progress
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.6)"])
    out = io.StringIO()
    _wait_with_progress({"toy": (proc, None, 0)}, {"toy": {"argv": ["--toy-only"]}},
                        time.monotonic() + 60, out)
    assert proc.poll() == 0
    first = out.getvalue().splitlines()[0]
    assert first.startswith("running 1 of 1: toy (--toy-only)") and first.endswith(" s")


@pytest.mark.child
def test_a_right_letter_with_a_wrong_reason_is_caught() -> None:
    """CLAIMS: numbers that A's text states are checked too, not only its predicate."""
    metrics = {"full": {**toy(), "toy_diffusion_mean_radius": 0.99},
               "few_steps": {**toy(diff_hit=0.4), "toy_diffusion_mean_radius": 0.95}}
    assert EX2.predicates["A"](metrics)  # the letter holds ...
    assert false_claims(EX2, "A", metrics) == ["with 2 steps the mean radius is under 0.9"]
    metrics["few_steps"]["toy_diffusion_mean_radius"] = 0.8
    assert false_claims(EX2, "A", metrics) == []


# ---- the instructor's store of reference runs --------------------------------------------------
SMALL_TOY = {"argv": ["--toy-only", "--seed", "0", "--denoising_steps", "10", "--model_dim", "32",
                      "--device", "cpu"],
             "config": {"toy_only": True, "seed": 0, "denoising_steps": 10, "model_dim": 32}}


@pytest.mark.training
def test_the_store_reuses_a_finished_run_and_remakes_a_broken_one(tmp_path, monkeypatch):
    from graders.predict.runs import STORE_ENV, stored_runs
    monkeypatch.setenv(STORE_ENV, str(tmp_path / "store"))
    (first,) = stored_runs({"small": SMALL_TOY}).values()
    assert first.source == "graders" and first.directory.parent == tmp_path / "store"
    made = json.loads((first.directory / "run.json").read_text())["run_id"]
    (again,) = stored_runs({"other name": SMALL_TOY}).values()  # the name is not the key
    assert again.directory == first.directory and again.metrics == first.metrics
    assert json.loads((again.directory / "run.json").read_text())["run_id"] == made  # not rerun
    (first.directory / "metrics.json").write_text('{"toy_final_loss": ')  # a damaged store
    (fixed,) = stored_runs({"small": SMALL_TOY}).values()
    assert json.loads((fixed.directory / "run.json").read_text())["run_id"] != made
    assert fixed.metrics["toy_final_loss"] == first.metrics["toy_final_loss"]  # deterministic
    assert [p.name for p in (tmp_path / "store").iterdir()] == [first.directory.name]


def test_a_stored_run_belongs_to_the_whole_reference_package_and_the_arguments(tmp_path):
    from graders.predict.runs import code_key
    shutil.copytree(ROOT / "reference", tmp_path / "reference",
                    ignore=shutil.ignore_patterns("__pycache__"))
    before = code_key(tmp_path)
    assert before == code_key(ROOT)
    plumbing = tmp_path / "reference" / "plumbing.py"
    plumbing.write_text(plumbing.read_text() + "\n# a change outside diffusion.py\n")
    assert code_key(tmp_path) != before


def test_the_store_removes_only_abandoned_temporary_folders(tmp_path):
    from graders.predict.runs import RUN_TIMEOUT_S, remove_abandoned
    old, live, kept = (tmp_path / ".making-old", tmp_path / ".making-live", tmp_path / "abc123")
    for folder in (old, live, kept):
        folder.mkdir()
        (folder / "run.log").write_text("...")
    stale = time.time() - 2 * RUN_TIMEOUT_S - 60
    os.utime(old, (stale, stale))
    os.utime(kept, (stale, stale))  # a finished stored run is never swept, however old
    assert remove_abandoned(tmp_path) == [".making-old"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".making-live", "abc123"]
    assert remove_abandoned(tmp_path / "no such store") == []
