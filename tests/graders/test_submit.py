"""The hand-in (`python -m graders submit`) and the repository hand-in. A learner's checkout is
a learner release (`graders release --git`) where ex1 was predicted and checked for real and
ex3 fixed; its zip is graded by the real `grade-dir` of this checkout and by the Gradescope
runner's `grade_submission`, and its clone after a commit by `grade-dir`: ex1 keeps its
predict-then-run credit in each, because its record lives in the committed `predictions/`."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.instructor.intake import is_submission
from tests import ROOT
from tests.graders.authoring.test_release import SOLUTIONS, fixed, in_release

EX3 = "exercises/suggested/ex3_bughunt_forward_noise.py"


@pytest.fixture(scope="module")
def learner(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A learner's own checkout: ex1 predicted, then checked (a real toy run), then revised
    after its outcome was shown (recorded, not counted); ex3's first hint asked for, then ex3
    fixed."""
    home = tmp_path_factory.mktemp("learner") / "chapter"
    done = subprocess.run([sys.executable, "-m", "graders", "release", "--out", str(home),
                           "--git"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    for argv in (("predict", "ex1", "B"), ("check", "ex1"), ("predict", "ex1", "A", "--again"),
                 ("hint", "ex3")):
        done = in_release(home, "-m", "graders", *argv)
        assert done.returncode == 0, done.stdout + done.stderr
    ex3 = home / EX3
    ex3.write_text(fixed(ex3.read_text(), "forward_noise", SOLUTIONS / "ex3" / "solution.py"))
    return home


def grade_dir(folder: Path, out: Path) -> dict:
    """The real grade-dir of this checkout (the course's harness) on `folder`."""
    done = subprocess.run([sys.executable, "-m", "graders", "grade-dir", str(folder), "--json",
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 1), done.stdout + done.stderr
    return json.loads(out.read_text())


def states(results: dict) -> dict[str, str]:
    return {ex: data["state"] for ex, data in results["extra_data"].items()
            if isinstance(data, dict) and "state" in data}


@pytest.mark.child
def test_the_zip_is_laid_out_as_the_graders_read_it(learner: Path, tmp_path: Path) -> None:
    out = tmp_path / "hand-in.zip"
    done = in_release(learner, "-m", "graders", "submit", "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    names = zipfile.ZipFile(out).namelist()
    assert "predictions/ex1.json" in names and EX3 in names and "hints/ex3.json" in names
    assert "outputs/exercises/ex1/toy/metrics.json" in names
    assert "ex2: no prediction yet" in done.stdout
    # the revision after the outcome does not unsettle the prediction that counts
    assert "ex1: predictions/ex1.json (settled by a check; runs: toy)" in done.stdout
    again = tmp_path / "again.zip"
    in_release(learner, "-m", "graders", "submit", "--out", str(again))
    assert again.read_bytes() == out.read_bytes()   # the same work, the same bytes
    # graded with the course's own grade-dir, the zip unpacked in a class folder
    alice = tmp_path / "class" / "alice"
    zipfile.ZipFile(out).extractall(alice)
    results = grade_dir(tmp_path / "class", tmp_path / "results.json")["alice"]
    assert states(results) == {"ex1": "checked", "ex2": "not_attempted", "ex3": "passing",
                               "ex4": "not_attempted"}
    ex1 = results["extra_data"]["ex1"]
    assert ex1["metrics_verified"] is True          # the recorded hash matches the zipped run
    assert ex1["outcome_is_intended"] is True       # decided by the harness's key, not the record
    assert results["extra_data"]["ex3"]["hint_level"] == 1


@pytest.mark.child
@pytest.mark.skipif(bool(sandbox_unavailable()), reason="bubblewrap cannot run here")
def test_the_zip_grades_on_the_gradescope_runner(learner: Path, tmp_path: Path) -> None:
    from graders.instructor.autograder_run import Isolation, grade_submission
    out = tmp_path / "hand-in.zip"
    assert in_release(learner, "-m", "graders", "submit", "--out", str(out)).returncode == 0
    submission = tmp_path / "submission"
    zipfile.ZipFile(out).extractall(submission)
    _, found, _ = grade_submission(submission, Isolation("bubblewrap"), root=ROOT,
                                   say=lambda line: None)
    assert {ex: r.state for ex, r in found.items()} == {
        "ex1": "checked", "ex2": "not_attempted", "ex3": "passing", "ex4": "not_attempted"}


@pytest.mark.child
def test_a_repository_hand_in_keeps_the_predict_credit(learner: Path, tmp_path: Path) -> None:
    git = ["git", "-c", "user.name=l", "-c", "user.email=l@localhost", "-C", str(learner)]
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "my work"], check=True)
    clone = tmp_path / "class" / "bob"
    subprocess.run(["git", "clone", "-q", str(learner), str(clone)], check=True)
    assert (clone / "predictions" / "ex1.json").is_file()
    assert (clone / "hints" / "ex3.json").is_file()   # the hint steps travel too (committed)
    assert not (clone / ".z2r").exists() and not (clone / "outputs").exists()  # git-ignored
    results = grade_dir(tmp_path / "class", tmp_path / "results.json")["bob"]
    assert states(results)["ex1"] == "checked" and states(results)["ex3"] == "passing"
    assert results["extra_data"]["ex1"]["metrics_verified"] is None   # no runs: not checked
    assert results["extra_data"]["ex3"]["hint_level"] == 1


@pytest.mark.child
def test_an_old_record_under_z2r_is_still_read(learner: Path, tmp_path: Path) -> None:
    home = tmp_path / "old"
    shutil.copytree(learner, home, ignore=shutil.ignore_patterns(".git"))
    (home / ".z2r" / "predictions").mkdir(parents=True)
    (home / "predictions" / "ex1.json").rename(home / ".z2r" / "predictions" / "ex1.json")
    (home / ".z2r" / "hints").mkdir()
    (home / "hints" / "ex3.json").rename(home / ".z2r" / "hints" / "ex3.json")
    status = in_release(home, "-m", "graders", "status")
    assert "ex1  predict     checked" in status.stdout, status.stdout
    out = tmp_path / "hand-in.zip"
    assert in_release(home, "-m", "graders", "submit", "--out", str(out)).returncode == 0
    names = zipfile.ZipFile(out).namelist()
    assert "predictions/ex1.json" in names and "hints/ex3.json" in names  # at the new places
    # a new prediction is saved at the committed place, with the old history in it
    done = in_release(home, "-m", "graders", "predict", "ex1", "C", "--again")
    assert done.returncode == 0, done.stdout + done.stderr
    record = json.loads((home / "predictions" / "ex1.json").read_text())
    assert [e["choice"] for e in record["history"] if e["type"] == "prediction"] == ["B", "A", "C"]
    # and a submission holding only the old place is graded from it (intake)
    sub = tmp_path / "class" / "carol" / ".z2r" / "predictions"
    sub.mkdir(parents=True)
    shutil.copy2(home / ".z2r" / "predictions" / "ex1.json", sub / "ex1.json")
    results = grade_dir(tmp_path / "class" / "carol", tmp_path / "results.json")["carol"]
    assert states(results)["ex1"] == "checked"


@pytest.mark.child
def test_a_broken_record_refuses_the_hand_in(learner: Path, tmp_path: Path) -> None:
    home = tmp_path / "broken"
    shutil.copytree(learner, home, ignore=shutil.ignore_patterns(".git"))
    record = home / "predictions" / "ex1.json"
    data = json.loads(record.read_text())
    data["history"][0]["choice"] = "A"           # a hand edit
    record.write_text(json.dumps(data))
    out = tmp_path / "hand-in.zip"
    done = in_release(home, "-m", "graders", "submit", "--out", str(out))
    assert done.returncode == 2 and "edited by hand" in done.stderr, done.stderr
    assert "Nothing was written" in done.stderr and not out.exists()


def test_a_predictions_folder_alone_is_a_submission(tmp_path: Path) -> None:
    (tmp_path / "dave" / "predictions").mkdir(parents=True)
    assert not is_submission(tmp_path / "dave")           # empty: not a record folder
    (tmp_path / "dave" / "predictions" / "ex1.json").write_text("{}")
    assert is_submission(tmp_path / "dave")
    (tmp_path / "class" / "predictions").mkdir(parents=True)   # a learner called "predictions"
    (tmp_path / "class" / "predictions" / EX3.rsplit("/", 1)[1]).write_text("x")
    assert not is_submission(tmp_path / "class")


@pytest.mark.child
def test_a_linked_predictions_folder_is_refused(learner: Path, tmp_path: Path) -> None:
    """A `predictions/` linked to a classmate's folder would grade their record as this
    learner's: an error naming the link, as for a linked `.z2r/`."""
    classmate = tmp_path / "class" / "erin"
    shutil.copytree(learner / "predictions", classmate / "predictions")
    mallory = tmp_path / "class" / "mallory"
    mallory.mkdir()
    (mallory / "predictions").symlink_to(classmate / "predictions", target_is_directory=True)
    results = grade_dir(tmp_path / "class", tmp_path / "results.json")
    assert states(results["erin"])["ex1"] == "checked"
    assert states(results["mallory"])["ex1"] == "error"
    ex1 = [t for t in results["mallory"]["tests"] if t["name"].startswith("ex1")]
    assert "predictions is a symbolic link" in ex1[0]["output"], ex1
