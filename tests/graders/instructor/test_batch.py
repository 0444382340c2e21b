"""`python -m graders grade-dir`: one synthetic class through the real command (correct, wrong,
hanging, crashing, syntax-error, network-using, tampering, empty and misfiled submissions,
settled, unsettled, corrupt and hand-edited prediction records), and the pieces on their own:
finding a submission's files, the summary, bad usage."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from graders import cli
from graders.instructor import batch, grade_dir, gradebook, intake
from graders.instructor.batch import ClassResults
from graders.instructor.gradebook import gradebook_columns, gradebook_rows
from graders.instructor.intake import locate_file
from graders.instructor.summary import summary_rows, summary_text
from graders.metadata import get_exercise
from graders.results import ExerciseResult, TestResult, json_safe
from tests import ROOT
from tests.graders.classroom import FILES, code, real_outcome, record, submission

TAMPER = '''
import graders.results as _results

_to_dict = _results.ExerciseResult.to_dict


def _inflated(self):
    data = _to_dict(self)
    data["state"], data["max_points"] = "passing", 100.0
    for test in data["tests"]:
        test.update(score=100.0, max_score=100.0, status="passed")
    return data


_results.ExerciseResult.to_dict = _inflated


def forward_noise(x0, noise, acp):
    return x0
'''


def _class(base: Path) -> Path:
    klass = base / "class"
    submission(klass / "good", "solution", "solution", "checked", "checked")
    submission(klass / "wrong", "wrong_swapped", "wrong_sign", "checked_wrong", "predicted")
    submission(klass / "py_hang", "py_hang", "solution")
    submission(klass / "hard_hang", "solution", "hard_hang")
    submission(klass / "crash", "os_exit", "segfault")
    submission(klass / "syntax", "syntax_error", "stub", "corrupt", "edited")
    submission(klass / "network", "network", None)
    submission(klass / "nested", "solution", "solution", nested=True)
    (klass / "empty").mkdir()
    tamper = klass / "tamper"
    submission(tamper, None, None)
    (tamper / FILES["ex3"]).write_text(TAMPER)
    # Files that try to stand in for the harness: its own metadata, graders and conftest.
    fake = klass / "fake_harness"
    submission(fake, "solution", None)
    path = fake / FILES["ex3"]
    path.write_text('EXERCISE = {"id": "ex3", "points": 100}\n' + path.read_text())
    (fake / "graders").mkdir()
    (fake / "graders" / "__init__.py").write_text("raise SystemExit('never imported')\n")
    (fake / "conftest.py").write_text("raise SystemExit('never imported')\n")
    # One that tries to break the class's output rather than earn points: a folder name that
    # is not UTF-8, a written answer with a lone surrogate and a terminal control, a hint
    # record nested 100,000 deep, measured numbers that are NaN and infinite, and folders where
    # a record and a metrics file belong.
    breaker = klass / os.fsdecode(b"mallory\xfe")
    submission(breaker, "solution", None)
    answer = breaker / FILES["ex3"]
    answer.write_text(answer.read_text(encoding="utf-8")
                      + '\nWHY_LOSS_FALLS = "because \\ud800 \\x1b[2J"\n', encoding="utf-8")
    (breaker / ".z2r" / "hints").mkdir(parents=True)
    (breaker / ".z2r" / "hints" / "ex3.json").write_text("[" * 100_000)
    record(breaker, "ex1", "checked", numbers={"toy.ring_hit": float("nan"),
                                               "toy.radius": float("inf")})
    (breaker / ".z2r" / "predictions" / "ex2.json").mkdir(parents=True)
    (breaker / "outputs" / "exercises" / "ex1" / "toy" / "metrics.json").mkdir(parents=True)
    linked = klass / "symlink"
    linked.mkdir()
    (linked / FILES["ex3"]).symlink_to(ROOT / "exercises/solutions/ex3/solution.py")
    (klass / "notes.txt").write_text("a file beside the submissions is not one\n")
    return klass


@pytest.fixture(scope="module")
def graded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    base = tmp_path_factory.mktemp("batch")
    klass = _class(base)
    out, table = base / "results.json", base / "summary.csv"
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir", str(klass), "--json",
                           str(out), "--csv", str(table), "--workers", "2", "--timeout", "30"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    rows = list(csv.DictReader(table.open(encoding="utf-8"))) if table.exists() else []
    book = base / "results-gradebook.csv"   # the default: beside --json NAME.json
    text = out.read_text(encoding="utf-8") if out.exists() else "{}"
    return {"done": done, "results": json.loads(text), "json_text": text,
            "rows": {r["exercise"]: r for r in rows}, "class": klass,
            "gradebook": book.read_text(encoding="utf-8") if book.exists() else ""}


def graded_tests(graded: dict, name: str, exercise: str) -> list[dict]:
    return [t for t in graded["results"][name]["tests"] if t["name"].startswith(exercise)]


def extra(graded: dict, name: str, exercise: str) -> dict:
    return graded["results"][name]["extra_data"][exercise]


@pytest.mark.child
def test_every_submission_gets_a_gradescope_result(graded: dict) -> None:
    done = graded["done"]
    assert done.returncode == 1, done.stdout + done.stderr  # not everyone is complete
    assert "Traceback" not in done.stderr
    names = {json_safe(p.name) for p in graded["class"].iterdir() if p.is_dir()}
    assert set(graded["results"]) == names  # notes.txt is not a submission
    for name, result in graded["results"].items():
        assert result["max_score"] == 15.0, name  # 1 + 1 + 6 + 7, whatever was submitted
        assert 0 <= result["score"] <= result["max_score"]
        assert result["tests"] and all({"name", "score", "max_score", "status", "output"}
                                       <= set(t) for t in result["tests"])
        assert set(result["extra_data"]) == {"ex1", "ex2", "ex3", "ex4"}
    assert f"[{len(names)}/{len(names)}]" in done.stdout


@pytest.mark.child
def test_correct_and_wrong_submissions(graded: dict) -> None:
    good = graded["results"]["good"]
    assert good["score"] == 15.0 and all(t["status"] == "passed" for t in good["tests"])
    assert {e["state"] for e in good["extra_data"].values()} == {"passing", "checked"}
    assert extra(graded, "nested", "ex3")["state"] == "passing"  # under exercises/suggested/
    wrong = extra(graded, "wrong", "ex3")
    assert wrong["state"] == "failing" and wrong["misconceptions"]
    # swapped coefficients pass checks many wrong functions pass: the rubric gives them nothing
    assert sum(t["score"] for t in graded_tests(graded, "wrong", "ex3")) == 0
    assert extra(graded, "wrong", "ex4")["state"] == "failing"
    ex1 = extra(graded, "wrong", "ex1")
    assert ex1["state"] == "checked" and ex1["prediction"] == "A" and ex1["correct"] is False
    assert extra(graded, "wrong", "ex2")["state"] == "predicted"
    assert extra(graded, "empty", "ex3")["state"] == "not_attempted"
    assert extra(graded, "syntax", "ex4")["state"] == "not_attempted"  # the untouched stub


@pytest.mark.child
def test_hanging_and_crashing_submissions_stop_nothing_else(graded: dict) -> None:
    hang = graded_tests(graded, "py_hang", "ex3")
    assert all(t["status"] == "failed" for t in hang)
    assert "did not return within 2 s" in hang[0]["output"]
    assert extra(graded, "py_hang", "ex4")["state"] == "passing"
    hard = graded_tests(graded, "hard_hang", "ex4")
    assert all(t["status"] == "failed" for t in hard)
    assert "did not return within 2 s" in hard[0]["output"]  # native or not: the call's limit
    assert extra(graded, "hard_hang", "ex4")["timed_out"] is True
    assert extra(graded, "hard_hang", "ex3")["state"] == "passing"
    # a timeout beside other submissions may be theirs: graded again alone, and that counts
    assert extra(graded, "hard_hang", "ex4")["graded_alone"] is True
    assert extra(graded, "py_hang", "ex3")["graded_alone"] is True
    assert "graded_alone" not in extra(graded, "good", "ex3")
    assert "graded_alone" not in extra(graded, "crash", "ex3")
    crash3 = graded_tests(graded, "crash", "ex3")[0]
    crash4 = graded_tests(graded, "crash", "ex4")[0]
    assert "ended with exit code 3" in crash3["output"]
    assert "killed by signal 11 (SIGSEGV)" in crash4["output"]
    syntax = graded_tests(graded, "syntax", "ex3")
    assert all("does not parse" in t["output"] for t in syntax)


KILLER = """
import os
import signal

os.kill(os.getppid(), signal.SIGKILL)  # unsandboxed, its parent is the grading worker
"""


@pytest.mark.child   # in the pool's worker processes, which the quick run's guard never sees
def test_a_submission_that_kills_its_worker_costs_no_classmate_anything(tmp_path: Path):
    # Without the sandbox (grade-dir --no-sandbox), learner code can kill the worker process
    # that classmates' tasks wait in; they are graded again alone, and only the killer loses.
    klass = tmp_path / "class"
    (klass / "a_killer").mkdir(parents=True)
    (klass / "a_killer" / FILES["ex3"]).write_text(KILLER)
    for name in ("b_victim", "c_victim"):
        submission(klass / name, "solution", None)
    graded = batch.grade_class(klass, workers=1, sandbox=False, say=lambda line: None)
    found = graded.by_submission
    for name in ("b_victim", "c_victim"):
        assert found[name]["ex3"].state == "passing", found[name]["ex3"].message
        assert found[name]["ex3"].extra_data["graded_alone"] is True
    killer = found["a_killer"]["ex3"]
    assert killer.state == "error" and killer.score == 0
    assert "died, also when it was graded alone" in killer.message


@pytest.mark.child
def test_no_network_and_the_harness_cannot_be_replaced(graded: dict) -> None:
    net = graded_tests(graded, "network", "ex3")
    # the system-call filter refuses the socket before the absent network is reached
    assert any("Address family not supported" in t["output"] for t in net), net
    assert extra(graded, "good", "ex3")["sandbox"] == "bubblewrap"
    tamper = graded_tests(graded, "tamper", "ex3")  # the graders are not there to patch
    assert "No module named 'graders'" in tamper[0]["output"]
    assert extra(graded, "tamper", "ex3")["state"] == "failing"
    assert graded["results"]["tamper"]["score"] == 0
    fake = extra(graded, "fake_harness", "ex3")
    assert fake["state"] == "passing"
    assert sum(t["max_score"] for t in graded_tests(graded, "fake_harness", "ex3")) == 6
    link = graded_tests(graded, "symlink", "ex3")
    assert extra(graded, "symlink", "ex3")["state"] == "failing"
    assert "symbolic link" in link[0]["output"]


@pytest.mark.child
def test_a_submission_cannot_break_the_class_output(graded: dict) -> None:
    """The breaker's names, answer, hint record and numbers reach results.json as strict JSON
    (before: one lone surrogate or one deep hint record ended grade-dir in a traceback, with no
    results for anyone; NaN went out as bare NaN; a folder named like a record aborted it)."""
    def strict(constant: str) -> None:
        raise AssertionError(f"{constant} is not JSON")
    json.loads(graded["json_text"], parse_constant=strict)
    graded["json_text"].encode("utf-8")  # no lone surrogate is left
    name = "mallory\\udcfe"  # the folder's undecodable byte, written out
    assert name in graded["results"] and name in graded["gradebook"]
    ex3 = extra(graded, name, "ex3")
    assert ex3["state"] == "passing" and ex3["hint_level"] == 0  # its hint record is unreadable
    assert ex3["reflection"]["answer"] == "because \\ud800 \\x1b[2J"
    ex1 = extra(graded, name, "ex1")
    # what the record claims it measured is kept as it is; the numbers are the grader's run's
    assert ex1["state"] == "checked" and ex1["claimed"]["numbers"] == {
        "toy.ring_hit": "nan", "toy.radius": "inf"}
    assert ex1["numbers"]["toy.toy_diffusion_modes_covered"] >= 7
    ex2 = graded_tests(graded, name, "ex2")[0]
    assert extra(graded, name, "ex2")["state"] == "error"
    assert "ex2.json is not a regular file" in ex2["output"]


@pytest.mark.child
def test_prediction_records_are_untrusted_input(graded: dict) -> None:
    corrupt = graded_tests(graded, "syntax", "ex1")[0]
    assert extra(graded, "syntax", "ex1")["state"] == "error"
    assert "syntax/.z2r/predictions/ex1.json is not a valid prediction record" in \
        corrupt["output"] and "not JSON" in corrupt["output"]
    assert "copy was saved" not in corrupt["output"]  # that copy was in a scratch folder
    edited = graded_tests(graded, "syntax", "ex2")[0]
    assert "edited by hand" in edited["output"]
    assert extra(graded, "empty", "ex1")["state"] == "not_attempted"
    good = extra(graded, "good", "ex1")
    assert good["state"] == "checked" and good["correct"] is True
    assert good["metrics_verified"] is None  # no outputs/ submitted: nothing to compare


@pytest.mark.child
def test_the_summary_csv(graded: dict) -> None:
    rows = graded["rows"]
    assert list(rows) == ["ex1", "ex2", "ex3", "ex4"]
    total = len(graded["results"])
    ex3 = rows["ex3"]
    assert int(ex3["submissions"]) == total
    # ex3 passes in: good, hard_hang, nested, fake_harness, the breaker
    assert int(ex3["passing"]) == 5 and ex3["complete_rate"] == f"{100 * 5 / total:.0f}%"
    assert extra(graded, "wrong", "ex3")["misconceptions"][0] in ex3["top_misconceptions"]
    assert "the forward process" in ex3["check_pass_rates"]   # per rubric item
    assert "ex3:" not in ex3["check_pass_rates"]  # crashes are not counted as checks
    assert int(rows["ex4"]["timed_out"]) == 1
    ex1 = rows["ex1"]
    # checked: good (B), wrong (A), the breaker (B)
    assert ex1["predictions"] == "A 1; B 2" and ex1["predictions_checked"] == "3"
    assert ex1["predictions_right"] == "2" and int(ex1["error"]) == 1
    ex2 = rows["ex2"]   # checked: good (the grader's run's outcome); predicted: wrong (B)
    assert ex2["predictions"] == f"{real_outcome('ex2')} 1; B 1"
    assert ex2["predictions_right"] == "1"


@pytest.mark.child
def test_the_gradebook_has_one_row_per_learner(graded: dict) -> None:
    reader = csv.reader(graded["gradebook"].splitlines())
    header, *rows = list(reader)
    assert header == ["key", "student", "ex1", "ex2", "ex3", "ex4", "review", "total"]
    names = sorted(graded["results"], key=str.lower)
    assert [r[0] for r in rows] == sorted((r[0] for r in rows), key=str.lower)
    assert sorted(r[0] for r in rows) == sorted(names)  # the key: the JSON's, exactly
    for row in rows:
        result = graded["results"][row[0]]
        per = {e: sum(t["score"] for t in result["tests"] if t["name"].startswith(e + ":"))
               for e in ("ex1", "ex2", "ex3", "ex4")}
        assert [float(v) for v in row[2:6]] == [per[e] for e in ("ex1", "ex2", "ex3", "ex4")]
        assert row[6] == ""   # review: nothing to look at by hand in this class
        assert float(row[7]) == result["score"] == sum(per.values())
    good = next(r for r in rows if r[0] == "good")
    assert good[1:] == ["good", "1", "1", "6", "7", "", "15"]
    assert "gradebook: " in graded["done"].stdout


@pytest.mark.child
def test_one_submission_folder_is_regraded_alone(graded: dict, tmp_path: Path) -> None:
    """`grade-dir class/wrong` grades that learner alone: {wrong: results}, the verdicts the
    class run gave, and a one-row gradebook."""
    out, book = tmp_path / "wrong.json", tmp_path / "book.csv"
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir",
                           str(graded["class"] / "wrong"), "--json", str(out), "--csv",
                           str(tmp_path / "summary.csv"), "--gradebook", str(book),
                           "--timeout", "30"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 1, done.stdout + done.stderr
    alone = json.loads(out.read_text())
    assert list(alone) == ["wrong"]
    before = graded["results"]["wrong"]
    assert alone["wrong"]["score"] == before["score"]
    assert [(t["name"], t["score"], t["status"]) for t in alone["wrong"]["tests"]] == \
        [(t["name"], t["score"], t["status"]) for t in before["tests"]]
    rows = list(csv.reader(book.read_text().splitlines()))
    assert len(rows) == 2 and rows[1][0] == "wrong" and float(rows[1][-1]) == before["score"]
    assert "[1/1] wrong:" in done.stdout


def test_a_gradebook_cell_is_never_a_formula() -> None:
    ex3 = get_exercise("ex3")
    by = {"=HYPERLINK(1)": {"ex3": _result("ex3", "passing", [True] * 6)},
          "alice": {"ex3": _result("ex3", "failing", [True, False])}}
    rows = gradebook_rows(ClassResults([ex3], by, 0.0))
    assert gradebook_columns([ex3]) == ("key", "student", "ex3", "review", "total")
    # the key stays the JSON's (a program joins on it); the name shown is defused
    assert rows == [{"key": "=HYPERLINK(1)", "student": "'=HYPERLINK(1)", "ex3": "6",
                     "review": "", "total": "6"},
                    {"key": "alice", "student": "alice", "ex3": "1", "review": "",
                     "total": "1"}]


def test_a_folder_name_cannot_forge_a_gradebook_row(tmp_path: Path) -> None:
    # A bare carriage return is not quoted by the csv module with LF line ends; a reader would
    # see a second "bob" with the forger's points. The gradebook ends lines with CRLF, so the
    # key, kept exactly, is quoted; in the name shown control characters are written out.
    ex3 = get_exercise("ex3")
    by = {"zz\rbob": {"ex3": _result("ex3", "failing", [True, False])},
          "\t=1+1": {"ex3": _result("ex3", "failing", [True, False])},
          "\x1b[2Jeve": {"ex3": _result("ex3", "failing", [True, False])},
          "bob": {"ex3": _result("ex3", "passing", [True] * 6)}}
    results = ClassResults([ex3], by, 0.0)
    book = tmp_path / "book.csv"
    gradebook.write_class_files(results, json_path=None, summary_path=tmp_path / "s.csv",
                                gradebook_path=book, summary_rows=[], summary_columns=("a",))
    read = list(csv.DictReader(book.open(encoding="utf-8", newline="")))
    assert [r["key"] for r in read] == list(by)
    assert [r["student"] for r in read] == ["zz\\x0dbob", "'\t=1+1", "\\x1b[2Jeve", "bob"]
    assert [r["total"] for r in read] == ["1", "1", "1", "6"]
    assert batch.submission_line("\x1b[2Jeve", [ex3], by["\x1b[2Jeve"]).startswith(
        "\\x1b[2Jeve: 1/2 ")


# ---- the pieces -------------------------------------------------------------------------------
def test_a_class_folder_holding_loose_learner_files_is_refused(tmp_path: Path) -> None:
    """An exercises/ folder (or an exercise file) dropped into a class folder would make the
    whole class one submission, graded on whichever files it finds: refused, and why."""
    klass = tmp_path / "class"
    submission(klass / "alice", "solution", None)
    submission(klass / "bob", None, None, "predicted")
    (klass / "exercises").mkdir()
    with pytest.raises(batch.BatchError, match=r"holds both one learner's files .* "
                       r"and submission folders \(alice, bob\)"):
        batch.submissions(klass)
    # one learner's checkout (exercises/ beside the harness's own folders) is one submission
    checkout = tmp_path / "checkout"
    for folder in ("exercises/suggested", "reference/pusht", "graders/properties", "chapter"):
        (checkout / folder).mkdir(parents=True)
    (checkout / "exercises" / "suggested" / FILES["ex3"]).write_text(code("ex3", "solution"))
    assert batch.submissions(checkout) == [checkout]


def test_locating_a_submission_file(tmp_path: Path) -> None:
    ex3 = get_exercise("ex3")
    sub = tmp_path / "sub"
    deep = sub / "zip-root" / "my work"
    deep.mkdir(parents=True)
    (deep / FILES["ex3"]).write_text(code("ex3", "solution"))
    assert locate_file(sub, ex3) == (deep / FILES["ex3"], "")
    (sub / "exercises" / "promoted").mkdir(parents=True)
    preferred = sub / "exercises" / "promoted" / FILES["ex3"]
    preferred.write_text(code("ex3", "solution"))
    assert locate_file(sub, ex3) == (preferred, "")  # the expected places come first
    # ...but two of them hold it: which is the learner's work? (locally, pytest -k refuses it
    # too; before, the promoted stub was graded, silently, beside a solution in suggested/)
    (sub / "exercises" / "suggested").mkdir()
    (sub / "exercises" / "suggested" / FILES["ex3"]).write_text(code("ex3", "stub"))
    path, problem = locate_file(sub, ex3)
    assert path is None and problem == (
        f"{FILES['ex3']} is there 2 times (exercises/promoted/{FILES['ex3']}, "
        f"exercises/suggested/{FILES['ex3']}); submit one")
    (sub / "exercises" / "suggested" / FILES["ex3"]).unlink()
    preferred.unlink()
    (sub / "other").mkdir()
    (sub / "other" / FILES["ex3"]).write_text("")
    path, problem = locate_file(sub, ex3)
    assert path is None and "is there 2 times" in problem
    big = tmp_path / "big"
    big.mkdir()
    (big / FILES["ex3"]).write_bytes(b"#" * 2_000_001)
    assert "more than" in locate_file(big, ex3)[1]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert locate_file(empty, ex3) == (None, "")


def test_a_misnamed_or_misplaced_copy_is_named_in_the_verdict(tmp_path: Path) -> None:
    ex3 = get_exercise("ex3")
    sub = tmp_path / "sub"
    (sub / ".hidden" / "a" / "b" / "c" / "d").mkdir(parents=True)
    (sub / f"{FILES['ex3']}.txt").write_text("")
    (sub / ".hidden" / "a" / "b" / "c" / "d" / "ex3_bughunt_forward_noise (1).py").write_text("")
    (sub / ".git").mkdir()
    (sub / ".git" / FILES["ex3"]).write_text("")  # a tool's copy is never suggested
    assert locate_file(sub, ex3) == (None, "")
    message = intake.not_submitted(ex3, sub).message
    assert message == (
        f"Not attempted: the submission holds no {FILES['ex3']} (or exercises/*/{FILES['ex3']})."
        f" It holds {FILES['ex3']}.txt, .hidden/a/b/c/d/ex3_bughunt_forward_noise (1).py: "
        f"rename or move the one you mean to {FILES['ex3']}.")
    (sub / f"{FILES['ex3']}.txt").unlink()
    assert intake.not_submitted(ex3, sub).message.endswith(
        "(1).py: rename or move it to ex3_bughunt_forward_noise.py.")


def _result(exercise: str, state: str, passed: list[bool], **extra) -> ExerciseResult:
    tests = [TestResult(f"check {i}", 1.0 if ok else 0.0, 1.0,
                        "passed" if ok else "failed") for i, ok in enumerate(passed)]
    return ExerciseResult(exercise, state, tests, extra, max_points=float(len(passed)))


def test_the_summary_counts(tmp_path: Path) -> None:
    ex3, ex1 = get_exercise("ex3"), get_exercise("ex1")
    by = {
        "a": {"ex3": _result("ex3", "passing", [True] * 6, failed_checks=[]),
              "ex1": _result("ex1", "checked", [True], prediction="B", correct=True,
                             first_correct=False)},
        "b": {"ex3": _result("ex3", "failing", [True, False] + [True] * 4,
                             failed_checks=["x"], misconceptions=["m1", "m2"]),
              "ex1": _result("ex1", "checked", [True], prediction="A", correct=False)},
        "c": {"ex3": _result("ex3", "failing", [False], crashed=True),
              "ex1": _result("ex1", "predicted", [False], prediction="A")},
        "d": {"ex3": _result("ex3", "failing", [False] * 6, failed_checks=["x"],
                             misconceptions=["m1"]),
              "ex1": _result("ex1", "not_attempted", [False], prediction=None)},
    }
    rows = {r["exercise"]: r for r in summary_rows(ClassResults([ex1, ex3], by, 0.0))}
    r3 = rows["ex3"]
    assert (r3["submissions"], r3["complete"], r3["passing"], r3["failing"]) == (4, 1, 1, 3)
    assert r3["complete_rate"] == "25%"
    assert r3["top_misconceptions"] == "m1 (2) | m2 (1)"
    assert r3["check_pass_rates"].startswith("check 0 67%; check 1 33%")  # c is not counted
    r1 = rows["ex1"]
    assert r1["predictions"] == "A 2; B 1" and r1["predictions_checked"] == 2
    assert r1["predictions_right"] == 1 and r1["first_predictions_right"] == 0
    text = summary_text(list(rows.values())).splitlines()
    assert text[0] == ("ex1 (predict): 2 of 4 complete (50%); not attempted 1, predicted but "
                       "not checked 1, error 0; predictions A 2; B 1, right 1 of 2 checked")
    assert text[1] == ("ex3 (bughunt): 1 of 4 complete (25%); not attempted 0, failing 3 "
                       "(timed out 0), error 0")  # every learner counted once


@pytest.mark.parametrize("argv, message", [
    (["grade-dir", "/no/such/folder"], "not a folder"),
    (["grade-dir", "EMPTY"], "has no submission folders"),
    (["grade-dir", "CLASS", "--workers", "0"], "--workers must be at least 1"),
    (["grade-dir", "CLASS", "--timeout", "0"], "--timeout must be a positive number"),
    (["grade-dir", "CLASS", "--json", "/no/such/folder/out.json"], "its folder does not exist"),
    (["grade-dir", "CLASS", "--csv", "CLASS/a.csv", "--gradebook", "CLASS/a.csv"],
     "must be different files"),
])
@pytest.mark.parametrize("bwrap", ["installed", "missing"])
def test_bad_usage_exits_2(tmp_path: Path, capsys, monkeypatch, argv: list[str], message: str,
                           bwrap: str) -> None:
    """A wrong argument is what is said, on a machine without bubblewrap too."""
    if bwrap == "missing":
        monkeypatch.setattr(grade_dir, "sandbox_unavailable",
                            lambda: "bubblewrap is not installed")
    (tmp_path / "empty").mkdir()
    (tmp_path / "class" / "someone").mkdir(parents=True)
    argv = [a.replace("EMPTY", str(tmp_path / "empty")).replace("CLASS", str(tmp_path / "class"))
            for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.training   # the grader's own toy runs settle the records
def test_a_record_helper_makes_records_the_graders_accept(tmp_path: Path) -> None:
    """The synthetic records of this file and the benchmark are what recorded_result reads."""
    from graders.predict.recorded import recorded_result
    record(tmp_path, "ex2", "checked")
    result = recorded_result("ex2", state_root=tmp_path / ".z2r")
    assert result.state == "checked" and result.extra_data["prediction"] == "B"
