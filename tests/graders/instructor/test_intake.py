"""One grade whichever way it is computed, on runs the grader has seen (issue 29, items 1-2).

A learner's honest work (ex1 and ex2 predicted, then settled by the real `check` code on the
reference's own runs; ex3 and ex4 solved; a hint step reached) is handed in in every shape the
graders read: flat files with flat records, a checkout, a checkout wrapped in one folder, the
`submit` zip unpacked, and an old checkout with its records under `.z2r/`. Each is graded by
`grade-dir` (its in-process command, writing the class's JSON) and by the Gradescope runner's
`grade_submission`; scores, tests and verdicts must be the same both ways.

Records are then forged and edited: the graders re-run the exercise's configuration
themselves (the session's run store: the toy runs are made once and shared with every test),
so a record's claim that disagrees with the grader's run no longer earns the point.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path

import pytest

from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.instructor.autograder_run import Isolation, grade_submission
from graders.instructor.grade_dir import grade_dir_command
from graders.instructor.intake import grade_record, submission_folder
from graders.metadata import get_exercise
from graders.predict import grade_predict
from graders.predict.exercise import load_exercise
from graders.predict.rerun import DISAGREES, own_runs
from graders.predict.state import new_state, save_state, state_path
from graders.profiles import KEY_ENV
from tests import ROOT
from tests.graders.classroom import FILES, code, real_outcome, wrong_choice

# the graders' sandboxed children, and their own toy runs that settle the records
pytestmark = [pytest.mark.child, pytest.mark.training]

NEEDS_BWRAP = pytest.mark.skipif(bool(sandbox_unavailable()), reason="bubblewrap cannot make "
                                 "a sandbox here")
CODE = {ex: f"exercises/suggested/{name}" for ex, name in FILES.items()}


def _settle(work: Path, exercise: str, choice: str, metrics: dict | None = None) -> None:
    """`choice` committed a minute before the runs, then settled by the real check code
    (grade_predict, reusing the runs) into work/predictions/EX.json. The runs are the grader's
    own (copied from the run store, as a learner's check would have made them), or, with
    `metrics`, hand-made files of those numbers."""
    ex = load_exercise(exercise)
    runs = own_runs(ex.runs)
    outputs = work / "outputs" / "exercises"
    for name, evidence in runs.items():
        target = outputs / exercise / name
        shutil.copytree(evidence.directory, target, dirs_exist_ok=True)
        if metrics is not None:   # a forger's file, and a run.json that vouches for it
            body = {**evidence.metrics, **metrics.get(name, {})}
            (target / "metrics.json").write_text(json.dumps(body))
            stamp = json.loads((target / "run.json").read_text())
            stamp["metrics_sha256"] = hashlib.sha256(
                (target / "metrics.json").read_bytes()).hexdigest()
            (target / "run.json").write_text(json.dumps(stamp))
    started = min(e.started_ns for e in runs.values())
    state = new_state(exercise, work)
    state.add_prediction(choice, now_ns=started - 60 * 10**9)
    save_state(state)
    result = grade_predict(ex, run=False, state_root=work, outputs_root=outputs)
    assert result.state == "checked", result.message


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The learner's state: predictions/, outputs/exercises/, hints/ (Z2R_STATE_DIR's shape),
    ex1 predicted right and ex2 wrong."""
    home = tmp_path_factory.mktemp("learner") / "state"
    home.mkdir()
    _settle(home, "ex1", real_outcome("ex1"))
    _settle(home, "ex2", wrong_choice("ex2"))
    (home / "hints").mkdir()
    (home / "hints" / "ex3.json").write_text('{"level": 2, "time": "2026-01-01 00:00:00 UTC"}')
    return home


def _checkout(work: Path, sub: Path, *, records: tuple[str, ...] = ("predictions",)) -> None:
    """A learner's checkout as graders read it: the code files at their place, the records
    under `records`, the runs under outputs/, the hint step under .z2r/hints/."""
    for ex, rel in CODE.items():
        (sub / rel).parent.mkdir(parents=True, exist_ok=True)
        (sub / rel).write_text(code(ex, "solution"))
    (sub / Path(*records)).mkdir(parents=True)
    for ex in ("ex1", "ex2"):
        shutil.copy(state_path(ex, work), sub / Path(*records) / f"{ex}.json")
    shutil.copytree(work / "outputs", sub / "outputs")
    (sub / ".z2r" / "hints").mkdir(parents=True, exist_ok=True)
    shutil.copy(work / "hints" / "ex3.json", sub / ".z2r" / "hints" / "ex3.json")


def _shapes(work: Path, base: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """Every upload shape, each one learner's folder of the class folder `base`."""
    flat = base / "flat"                       # a drag and drop of the files themselves
    flat.mkdir(parents=True)
    for ex, name in FILES.items():
        (flat / name).write_text(code(ex, "solution"))
    for ex in ("ex1", "ex2"):
        shutil.copy(state_path(ex, work), flat / f"{ex}.json")
    _checkout(work, base / "checkout")
    _checkout(work, base / "wrapped" / "chapter-main")   # a zip or clone of it, in its folder
    _checkout(work, base / "legacy", records=(".z2r", "predictions"))
    # the learner's own `python -m graders submit`, its zip unpacked as Gradescope unpacks it
    from graders.predict.runs import OUTPUTS_ENV
    from graders.predict.state import STATE_ENV
    from graders.submit import hand_in, zip_bytes
    monkeypatch.setenv(STATE_ENV, str(work))
    monkeypatch.setenv(OUTPUTS_ENV, str(work / "outputs" / "exercises"))
    files, lines = hand_in(ROOT)
    monkeypatch.delenv(STATE_ENV)
    monkeypatch.delenv(OUTPUTS_ENV)
    assert "ex1: predictions/ex1.json (settled by a check; runs: toy)" in lines
    for ex, rel in CODE.items():   # the harness's stubs stand in for the learner's files
        files[rel] = code(ex, "solution").encode()
    (base / "submit.zip").write_bytes(zip_bytes(files))
    with zipfile.ZipFile(base / "submit.zip") as archive:
        archive.extractall(base / "submitted")
    (base / "submit.zip").unlink()   # a class folder holds folders
    return {p.name: p for p in base.iterdir()}


def _verdicts(found: dict) -> dict:
    """What must not depend on the grader: per exercise its state, score, tests and the
    verdicts kept for the instructor."""
    keep = ("prediction", "outcome", "correct", "run_verdict", "claimed_run_disagrees",
            "metrics_verified", "hint_level", "failed_checks")
    out = {}
    for ex, r in found.items():
        r = r if isinstance(r, dict) else r.to_dict()
        extra = r["extra_data"]
        out[ex] = (r["state"], r["score"],
                   [(t["name"].removeprefix(f"{ex}: "), t["score"], t["status"])
                    for t in r["tests"]],
                   {k: extra.get(k) for k in keep})
    return out


@NEEDS_BWRAP
def test_every_upload_shape_grades_the_same_both_ways(work: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    shapes = _shapes(work, tmp_path / "class", monkeypatch)
    assert set(shapes) == {"flat", "checkout", "wrapped", "legacy", "submitted"}
    out = tmp_path / "results.json"
    code_ = grade_dir_command(tmp_path / "class", json_path=str(out), workers=2,
                              say=lambda line: None)
    assert code_ == 0   # every item of every shape complete
    by_dir = json.loads(out.read_text())
    for name, folder in shapes.items():
        _, found, shown = grade_submission(folder, Isolation("bubblewrap"), root=ROOT,
                                           say=lambda line: None)
        ours = _verdicts(found)
        theirs = _verdicts({ex: {"state": d["state"], "score": sum(
            t["score"] for t in by_dir[name]["tests"] if t["name"].startswith(ex)),
            "tests": [t for t in by_dir[name]["tests"] if t["name"].startswith(ex)],
            "extra_data": d} for ex, d in by_dir[name]["extra_data"].items()})
        assert ours == theirs, name
        assert by_dir[name]["score"] == 15.0, name
        assert shown == ("chapter-main" if name == "wrapped" else ""), name
        ex1, ex2 = found["ex1"].extra_data, found["ex2"].extra_data
        assert (ex1["correct"], ex2["correct"]) == (True, False), name
        assert ex1["run_verdict"] == ex2["run_verdict"] == "claimed run agrees", name
        assert ex1["self_reported"] is True and "before the run" in ex1["self_reported_part"]
        # the runs travel in a checkout and the zip, not in a drag and drop of records
        assert ex1["metrics_verified"] is (None if name == "flat" else True), name
        # the hint step is read wherever the upload holds .z2r/hints/
        assert found["ex3"].extra_data["hint_level"] == (0 if name == "flat" else 2), name
    assert "self-reported" in found["ex1"].message.lower()
    assert "prediction was committed before the outcome was seen" in found["ex1"].message
    # and the learner's own `check` of the same record and runs says what the graders say
    for ex in ("ex1", "ex2"):
        mine = grade_predict(load_exercise(ex), run=False, state_root=work,
                             outputs_root=work / "outputs" / "exercises")
        assert (mine.state, mine.score, mine.extra_data["outcome"],
                mine.extra_data["correct"]) == (found[ex].state, found[ex].score,
                                                found[ex].extra_data["outcome"],
                                                found[ex].extra_data["correct"]), ex


def test_a_submission_wrapped_in_one_folder_is_read_inside_it(tmp_path: Path) -> None:
    (tmp_path / "up" / "repo" / "predictions").mkdir(parents=True)
    (tmp_path / "up" / "repo" / "predictions" / "ex1.json").write_text("{}")
    (tmp_path / "up" / "__MACOSX").mkdir()
    assert submission_folder(tmp_path / "up") == tmp_path / "up" / "repo"
    (tmp_path / "up" / "other").mkdir()   # two folders: which one is meant is not guessed
    assert submission_folder(tmp_path / "up") == tmp_path / "up"


# ---- runs the grader has seen --------------------------------------------------------------
def _only_records(work: Path, sub: Path) -> Path:
    sub.mkdir(parents=True)
    (sub / "predictions").mkdir()
    for ex in ("ex1", "ex2"):
        if state_path(ex, work).exists():
            shutil.copy(state_path(ex, work), sub / "predictions" / f"{ex}.json")
    if (work / "outputs").exists():
        shutil.copytree(work / "outputs", sub / "outputs")
    return sub


def test_a_forged_record_with_matching_hashes_is_judged_on_the_graders_run(
        tmp_path: Path) -> None:
    """The issue's forgery: a wrong prediction, a hand-made metrics.json that makes it right,
    a run.json vouching for it and the real check code recording the matching hash."""
    truth = real_outcome("ex1")
    forged = "C" if truth != "C" else "A"
    work = tmp_path / "forger"
    work.mkdir()
    # C: the regression covers more sectors than diffusion
    _settle(work, "ex1", forged, metrics={"toy": {"toy_regress_modes_covered": 8,
                                                  "toy_diffusion_modes_covered": 3}})
    claimed = json.loads(state_path("ex1", work).read_text())["history"][-1]
    assert claimed["outcome"] == forged   # the forger's record says the prediction held
    sub = _only_records(work, tmp_path / "class" / "forger")
    for result in (grade_record(sub, get_exercise("ex1")),
                   grade_submission(sub, Isolation("none", "test"), root=ROOT,
                                    say=lambda line: None)[1]["ex1"]):
        extra = result.extra_data
        assert result.state == "predicted" and result.score == 0.0
        assert extra["correct"] is False and extra["metrics_verified"] is False
        assert extra["outcome"] == truth and extra["claimed"]["outcome"] == forged
        assert extra["run_verdict"] == DISAGREES and extra["claimed_run_disagrees"] is True
        assert DISAGREES.capitalize() in result.message
        assert f"measured outcome {forged}" in result.message


def test_the_summary_and_the_gradebook_show_a_claim_that_disagrees(work: Path,
                                                                   tmp_path: Path) -> None:
    """A forger beside an honest learner (records only, so no code runs): the class's summary
    counts the disagreeing claim and the gradebook's review column names it, for the forger
    alone."""
    import csv
    truth = real_outcome("ex1")
    forger = tmp_path / "forger-work"
    forger.mkdir()
    _settle(forger, "ex1", "C" if truth != "C" else "A",
            metrics={"toy": {"toy_regress_modes_covered": 8, "toy_diffusion_modes_covered": 3}})
    _only_records(forger, tmp_path / "class" / "forger")
    _only_records(work, tmp_path / "class" / "honest")
    out = tmp_path / "class.json"
    lines: list[str] = []
    grade_dir_command(tmp_path / "class", json_path=str(out), no_sandbox=True, say=lines.append)
    summary = {r["exercise"]: r for r in csv.DictReader(
        (tmp_path / "class-summary.csv").open(newline="", encoding="utf-8"))}
    assert summary["ex1"]["claimed_runs_disagree"] == "1"
    assert summary["ex2"]["claimed_runs_disagree"] == "0"
    book = {r["key"]: r for r in csv.DictReader(
        (tmp_path / "class-gradebook.csv").open(newline="", encoding="utf-8"))}
    assert book["forger"]["review"] == f"ex1: {DISAGREES}" and book["forger"]["ex1"] == "0"
    assert book["honest"]["review"] == "" and book["honest"]["ex1"] == "1"
    assert any("claimed run disagrees 1" in line for line in lines), lines


def test_a_claim_of_the_true_outcome_over_hand_made_metrics_disagrees() -> None:
    """The record's outcome is the grader's, and the metrics file it vouches for (its hash is
    the record's) is hand-made: the exercise's predicates on that file give another outcome."""
    from graders.predict.rerun import compare
    ex = load_exercise("ex1")
    own = own_runs(ex.runs)
    truth = real_outcome("ex1")
    body = {**own["toy"].metrics, "toy_regress_modes_covered": 8,
            "toy_diffusion_modes_covered": 3}
    data = json.dumps(body).encode()
    record = {"outcome": truth, "runs": {"toy": {
        "metrics_sha256": hashlib.sha256(data).hexdigest()}}}
    seen = compare(ex, record, own, {"toy": data})
    assert seen.outcome == truth and seen.verified is False
    assert seen.verdict == DISAGREES and len(seen.disagreements) == 1
    assert "predicates on the handed-in metrics give outcome C" in seen.disagreements[0]
    honest = json.dumps(own["toy"].metrics).encode()   # the same numbers: nothing to say
    record["runs"]["toy"]["metrics_sha256"] = hashlib.sha256(honest).hexdigest()
    seen = compare(ex, record, own, {"toy": honest})
    assert (seen.disagreements, seen.verified) == ([], True)
    assert compare(ex, record, own, {"toy": None}).verified is None   # nothing handed in


def test_metrics_edited_after_the_check_lose_the_point(work: Path, tmp_path: Path) -> None:
    honest = grade_record(_only_records(work, tmp_path / "honest"), get_exercise("ex1"))
    assert (honest.state, honest.score) == ("checked", 1.0)
    assert honest.extra_data["metrics_verified"] is True
    edited = _only_records(work, tmp_path / "edited")
    path = edited / "outputs" / "exercises" / "ex1" / "toy" / "metrics.json"
    body = json.loads(path.read_text())
    body["toy_regress_modes_covered"] = 5
    path.write_text(json.dumps(body))
    result = grade_record(edited, get_exercise("ex1"))
    assert (result.state, result.score) == ("predicted", 0.0)
    assert result.extra_data["metrics_verified"] is False
    assert result.extra_data["run_verdict"] == DISAGREES
    assert "was changed after the check" in result.message
    # the same run made again (only its wall time differs): the numbers are the grader's
    again = _only_records(work, tmp_path / "again")
    path = again / "outputs" / "exercises" / "ex1" / "toy" / "metrics.json"
    body = json.loads(path.read_text())
    body["provenance"]["wall_time_s"] += 1.5
    path.write_text(json.dumps(body))
    rerun = grade_record(again, get_exercise("ex1"))
    assert (rerun.state, rerun.score) == ("checked", 1.0)
    assert rerun.extra_data["metrics_verified"] is False   # not the file the check read
    assert "a run made again" in rerun.message


def test_grade_dir_puts_the_grading_key_variable_back(work: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Records only (no code is run): grade-dir sets the course's key while it grades."""
    _only_records(work, tmp_path / "class" / "a")
    if sandbox_unavailable():
        pytest.skip("grade-dir refuses to start without a sandbox")
    for before in (None, "a key of the caller's own, long enough to be one"):
        if before is None:
            monkeypatch.delenv(KEY_ENV, raising=False)
        else:
            monkeypatch.setenv(KEY_ENV, before)
        grade_dir_command(tmp_path / "class", json_path=str(tmp_path / "r.json"),
                          say=lambda line: None)
        assert os.environ.get(KEY_ENV) == before
