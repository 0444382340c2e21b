"""`python -m graders`: status, check (Gradescope JSON), predict routing; exit codes 0 / 1 / 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from graders import cli, grading
from tests import ROOT

SOLUTION3 = ROOT / "exercises/solutions/ex3/solution.py"
WRONG3 = ROOT / "exercises/solutions/ex3/wrong_swapped.py"


@pytest.fixture(autouse=True)
def derandomized(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A repository with only the property-graded exercises (no predict runs launched)."""
    for name in ("ex3_bughunt_forward_noise.py", "ex4_completion_reverse_step.py"):
        target = tmp_path / "exercises/suggested" / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / "exercises/suggested" / name, target)
    return tmp_path


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.child
def test_status_lists_each_exercise_with_state_and_next_command(root, capsys):
    code, out, _ = run(["--root", str(root), "status"], capsys)
    assert code == 1
    lines = out.splitlines()
    assert lines[0].split() == ["id", "kind", "state", "next"]
    assert lines[1].startswith("ex3  bughunt") and "not attempted" in lines[1]
    assert "pytest -k ex3" in lines[1]
    assert lines[2].startswith("ex4  completion") and "not attempted" in lines[2]
    assert "0 of 2 exercises complete." in out


@pytest.mark.child
def test_check_passes_a_solution_and_writes_gradescope_json(root, capsys, tmp_path):
    target = tmp_path / "out" / "results.json"
    target.parent.mkdir()
    code, out, _ = run(["--root", str(root), "check", "ex3", "--impl", str(SOLUTION3),
                        "--json", str(target)], capsys)
    assert code == 0 and "ex3: passing" in out and f"wrote {target}" in out
    data = json.loads(target.read_text())
    assert data["score"] == data["max_score"] == 6
    assert len(data["tests"]) == 3 and all(t["status"] == "passed" for t in data["tests"])
    assert data["extra_data"]["ex3"]["state"] == "passing"
    assert [p.name for p in target.parent.iterdir()] == ["results.json"]


@pytest.mark.child
def test_check_json_to_stdout_keeps_stdout_pure(root, capsys):
    code, out, err = run(["--root", str(root), "check", "--json", "-"], capsys)
    assert code == 1
    data = json.loads(out)
    assert data["score"] == 0 and data["max_score"] == 13
    assert {d["state"] for d in data["extra_data"].values()} == {"not_attempted"}
    assert "ex3: not attempted" in err and "0 of 2 exercises complete" in err


@pytest.mark.child
def test_check_a_wrong_implementation_fails_with_partial_credit(root, capsys, monkeypatch):
    monkeypatch.setenv("Z2R_STATE_DIR", str(root / ".z2r"))
    # right for one acp at a time, wrong for a batch: the rubric's batch item alone is lost
    half = ROOT / "exercises/solutions/ex3/wrong_math_sqrt.py"
    code, out, _ = run(["--root", str(root), "check", "ex3", "--impl", str(half)], capsys)
    assert code == 1 and "ex3: failing, 2 of 3 rubric items earned (5/6 points)" in out
    # swapped coefficients pass the checks many wrong functions pass, and earn nothing
    code, out, _ = run(["--root", str(root), "check", "ex3", "--impl", str(WRONG3)], capsys)
    assert code == 1 and "ex3: failing, 0 of 3 rubric items earned (0/6 points)" in out
    assert "coefficients are swapped" not in out and "python -m graders hint ex3" in out
    for _ in range(2):  # hint grades the learner's own file: here, the shipped stub
        code, out, _ = run(["--root", str(root), "hint", "ex3"], capsys)
    assert code == 0 and "Likely misconception: the noise is scaled by its variance" in out
    code, out, _ = run(["--root", str(root), "hint", "ex3"], capsys)
    assert "Worked check" in out and "(expected" in out


@pytest.mark.parametrize("argv, message", [
    (["check", "ex9"], "no exercise 'ex9'; valid ids: ex3, ex4"),
    (["check", "ex3", "ex4", "--impl", str(SOLUTION3)], "name exactly one exercise"),
    (["check", "ex3", "--impl", "/no/such/file.py"], "no such file"),
    (["predict", "ex3", "A"], "not predict-then-run"),
    (["promote", "ex3"], "is not a checkout of the harness"),
    (["grade-dir", "somewhere"], "not a folder"),
    (["frobnicate"], "invalid choice"),
    ([], "COMMAND"),
    (["--time-limit", "0", "check"], "--time-limit must be a positive number"),
])
def test_bad_usage_exits_2_with_a_message(root, capsys, argv, message):
    code, out, err = run(["--root", str(root), *argv], capsys)
    assert code == 2
    assert message in err
    assert "Traceback" not in err + out


def test_an_empty_exercise_folder_is_not_ok(tmp_path, capsys):
    code, _, err = run(["--root", str(tmp_path), "check"], capsys)
    assert code == 2 and "no exercises found" in err


def test_predict_routes_to_graders_predict(monkeypatch, capsys):
    calls = []

    class FakePredict:
        @staticmethod
        def predict(exercise, choice, again):
            calls.append((exercise.id, choice, again))
            return 0

    monkeypatch.setattr(grading, "load_predict", lambda: FakePredict)
    code, _, _ = run(["predict", "ex1", "B", "--again"], capsys)
    assert code == 0 and calls == [("ex1", "B", True)]


@pytest.mark.child
def test_an_unregistered_hypothesis_profile_is_a_broken_environment(root, monkeypatch, capsys):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "no-such-profile")
    code, _, err = run(["--root", str(root), "check", "ex3"], capsys)
    assert code == 2 and "not a registered Hypothesis profile" in err


def test_the_module_entry_point_runs_in_a_real_process(root):
    proc = subprocess.run([sys.executable, "-m", "graders", "--root", str(root), "check", "ex3",
                           "--impl", str(WRONG3)], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 1, proc.stderr
    assert "ex3: failing" in proc.stdout and "Traceback" not in proc.stderr


@pytest.mark.child
def test_outside_the_venv_a_learner_command_says_what_to_type(tmp_path):
    """The system's Python (no torch here): one line naming `source .venv/bin/activate`."""
    system = shutil.which("python3.11") or shutil.which("python3")
    probe = subprocess.run([system, "-c", "import torch"], capture_output=True)
    if probe.returncode == 0:
        pytest.skip("the system Python has torch: nothing to say")
    for argv in (["-m", "graders", "status"], ["-m", "pytest", "-k", "ex3"]):
        done = subprocess.run([system, *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
        text = done.stdout + done.stderr
        if "No module named pytest" in text:
            continue  # no system pytest at all: nothing of ours ran
        assert done.returncode != 0 and "source .venv/bin/activate" in text, text
        assert "Traceback" not in text


@pytest.mark.child
def test_run_puts_the_learners_function_in_the_toy(tmp_path):
    """`run`: a right file gives the reference's numbers, a file that raises is reported,
    and the samples are drawn; the learner's code runs in the evaluator child."""
    from graders.experiment import run_with_your_code
    from graders.metadata import get_exercise
    lines: list[str] = []
    code = run_with_your_code(get_exercise("ex3"), SOLUTION3, tmp_path / "right", lines.append)
    text = "\n".join(lines)
    assert code == 0, text
    rows = [line for line in text.splitlines() if "ring_hit" in line]
    assert len(rows) == 2 and rows[0].split("ring_hit")[1] == rows[1].split("ring_hit")[1]
    svg = (tmp_path / "right" / "your-code.svg").read_text()
    assert svg.startswith("<svg") and svg.count("<circle") > 1000
    lines.clear()
    broken = tmp_path / "broken.py"
    broken.write_text("def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):\n"
                      "    raise ValueError('not yet')\n")
    code = run_with_your_code(get_exercise("ex4"), broken, tmp_path / "wrong", lines.append)
    text = "\n".join(lines)
    assert code == 1 and "the run stopped: ValueError: not yet" in text
    assert "reference posterior_mean" in text
    assert (tmp_path / "wrong" / "your-code.svg").exists()


def test_run_refuses_an_exercise_without_a_toy(capsys):
    code, _, err = run(["run", "ex1"], capsys)
    assert code == 2 and "has no toy run" in err
