"""Feedback that teaches: the failing property, the smallest case in the learner's terms, the
likely misconception; the written answer passed on ungraded; bounded output; no fix given away
in the bug hunt."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from graders import grade
from tests import ROOT

pytestmark = pytest.mark.child  # what make quick leaves out (tests/conftest.py)

V3, V4 = ROOT / "exercises/solutions/ex3", ROOT / "exercises/solutions/ex4"


@pytest.fixture(autouse=True)
def derandomized(monkeypatch, tmp_path):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")
    monkeypatch.setenv("Z2R_STATE_DIR", str(tmp_path / "state"))  # the ladder starts at 0


def climb(exercise: str, steps: int) -> None:
    from graders.properties.ladder import advance
    for _ in range(steps):
        advance(exercise)


def test_the_first_report_names_the_law_and_never_the_expected_value():
    result = grade("ex3")
    text = result.report()
    assert "not attempted" in text.splitlines()[1]
    forward = next(t for t in result.tests if "forward process" in t.name)  # a rubric item
    assert "sum to 0.75, not 1" in forward.output and "0.707107" in forward.output
    assert "Smallest failing case found" in forward.output
    assert "expected" not in text and "reference q_sample gives" not in text
    assert "Likely misconception" not in text and "python -m graders hint ex3" in text
    assert result.extra_data["hint_level"] == 0
    assert result.extra_data["misconceptions"]  # the instructor still gets the diagnosis


def test_the_ladder_adds_hint_then_misconception_then_a_worked_check():
    from graders.metadata import get_exercise
    climb("ex3", 1)
    text = grade("ex3").report()
    assert f"Hint: {get_exercise('ex3').hint}" in text and "Likely misconception" not in text
    climb("ex3", 1)
    text = grade("ex3").report()
    assert "the noise is scaled by its variance, 1 - acp, where its standard deviation" in text
    assert "variance is 0.75" in text and "Worked check" not in text
    climb("ex3", 1)
    result = grade("ex3")
    assert re.search(r"noise × 0\.\d+ \(expected 0\.\d+\)", result.report())
    assert result.extra_data["hint_level"] == 3
    assert grade("ex3", V3 / "solution.py").report().count("Hint:") == 0  # passing: no help


def test_the_bug_hunt_feedback_never_prints_the_fix():
    """Not at the first report, nor with all the help the ladder gives (hint, misconception,
    worked check): the stub and three near misses, graded in one evaluator."""
    from graders.grading import Job, grade_files
    from graders.metadata import get_exercise
    exercise = get_exercise("ex3")
    files = [exercise.path, V3 / "wrong_no_roots.py", V3 / "wrong_signal_no_root.py",
             V3 / "wrong_swapped.py"]
    jobs = [Job(exercise, path, path.name, "", step) for path in files for step in (0, 3)]
    for job, result in zip(jobs, grade_files(jobs), strict=True):
        assert not result.passed
        text = result.report().lower()
        assert job.hint_step < 3 or "worked check" in text  # the most help there is
        for fix in ("(1 - acp) ** 0.5", "sqrt(1 - acp)", "sqrt(1-acp)", "square root"):
            assert fix not in text, (job.path.name, job.hint_step, fix)


EX3_MISCONCEPTIONS = {
    "wrong_swapped": "coefficients are swapped",
    "wrong_sign": "wrong sign",
    "wrong_signal_no_root": "only the noise coefficient carried the bug",
    "wrong_clamped": "no clipping",
    "wrong_offset": "something is added",
    "wrong_fresh_noise": "must use the noise it is given",
    "wrong_in_place": "modifies its inputs in place",
    "wrong_math_sqrt": "not for a tensor of acp values",
}
EX4_MISCONCEPTIONS = {
    "wrong_swapped": "swapped",
    "wrong_ddim": "DDIM",
    "wrong_returns_x0": "returns x0 unchanged",
    "wrong_prev_no_root": "uses acp_prev where its square root belongs",
    "wrong_alpha_no_root": "uses alpha_t = 1 - beta_t where its square root belongs",
    "wrong_acp_for_alpha": "uses acp_t (the cumulative product)",
    "wrong_adds_noise": "no randomness",
    "wrong_clamped": "not clipped",
    "wrong_math_sqrt": "not for a batch of steps",
    "wrong_epsilon_denominator": "nearly right",
}


@pytest.mark.parametrize("variant, phrase", EX3_MISCONCEPTIONS.items())
def test_ex3_misconceptions(kill_matrix, variant, phrase):
    """The diagnosis of each stored misconception, from the session's kill matrix (graded as
    `grade` grades, ci profile). The ladder shows it from step 2: see the ladder test above."""
    result = kill_matrix[f"ex3/{variant}"].result
    assert any(phrase in m for m in result.extra_data["misconceptions"]), result.report()


@pytest.mark.parametrize("variant, phrase", EX4_MISCONCEPTIONS.items())
def test_ex4_misconceptions(kill_matrix, variant, phrase):
    result = kill_matrix[f"ex4/{variant}"].result
    assert any(phrase in m for m in result.extra_data["misconceptions"]), result.report()
    assert "Likely misconception" not in result.report()  # step 0: named on request only


def test_ex4_counterexamples_name_the_real_schedule_step():
    result = grade("ex4", V4 / "wrong_ddim.py")
    agree = result.tests[0]   # the rubric's posterior-weights item, which the agreement decides
    assert re.search(r"T = \d+, t = \d+: beta_t = [\d.e-]+, acp_t = [\d.e-]+, acp_prev = ",
                     agree.output)
    assert "weights x0 by" in agree.output and "(expected" not in agree.output


@pytest.mark.parametrize("exercise", ["ex3", "ex4"])
def test_a_failure_on_the_training_size_batch_still_names_one_element(kill_matrix, exercise):
    # The sampler's 2,000-point case fails only a function that is right on small inputs: its
    # message abbreviates the batch and still gets to the element that is wrong.
    result = kill_matrix[f"{exercise}/wrong_small_inputs_only"].result
    agree = result.tests[0]   # the rubric item the agreement check decides
    assert "shape (2000, 2)" in agree.output and "more characters not shown" not in agree.output
    assert " gives " in agree.output and "off by" in agree.output


def _with_answer(tmp_path: Path, sentence: str) -> Path:
    source = (ROOT / "exercises/suggested/ex3_bughunt_forward_noise.py").read_text()
    text = source.replace('WHY_LOSS_FALLS = ""', f"WHY_LOSS_FALLS = {sentence!r}")
    assert text != source
    path = tmp_path / "ex3.py"
    path.write_text(text)
    return path


def test_the_written_answer_is_reminded_while_empty_and_passed_on_ungraded(tmp_path):
    empty = grade("ex3")
    assert "Reminder:" in empty.message and "WHY_LOSS_FALLS" in empty.message
    assert empty.extra_data["reflection"]["answer"] == ""
    sentence = "The model still learns to predict the noise it was given."
    answered = grade("ex3", _with_answer(tmp_path, sentence))
    assert answered.extra_data["reflection"] == {
        "variable": "WHY_LOSS_FALLS", "question": answered.extra_data["reflection"]["question"],
        "answer": sentence}
    assert "Reminder:" not in answered.message
    assert answered.score == empty.score and answered.state == empty.state  # ungraded


def test_megabytes_of_learner_output_stay_bounded():
    result = grade("ex3", V3 / "hostile_prints_megabytes.py")
    assert result.passed
    assert result.extra_data["printed_characters"] > 10_000_000
    assert len(result.report()) < 12_000
    assert "more characters not shown" in result.report()


def test_a_hang_reports_the_limit_and_the_call(tmp_path):
    result = grade("ex3", V3 / "hostile_hangs.py", time_limit=0.2)
    text = result.report()
    assert "did not return within 0.2 s" in text and "forward_noise(x0 = [" in text
    assert result.state == "failing"
    assert result.score == 0 and not any(t.passed for t in result.tests)
    assert all("not run: " in t.output for t in result.tests)             # not waited
    assert result.extra_data["timed_out"] is True                         # out again


def test_the_same_failure_reads_the_same_twice_under_the_ci_profile():
    first = grade("ex4", V4 / "wrong_offset.py").report()
    assert grade("ex4", V4 / "wrong_offset.py").report() == first


def test_what_the_learners_code_prints_cannot_pass_for_the_report(tmp_path):
    """Printed lines, and the further lines of an exception's message, are quoted behind the
    report's learner mark: none of them starts a line of the report."""
    from graders.results import LEARNER_MARK
    fake = "ex3: passing, 3 of 3 rubric items earned (6/6 points)"
    path = tmp_path / "ex3.py"
    path.write_text(
        "def forward_noise(x0, noise, acp):\n"
        f"    print({fake!r})\n"
        f"    print('[PASS] forged\\r[PASS] forged too')\n"
        f"    raise ValueError('boom\\n{fake}')\n")
    report = grade("ex3", path).report()
    lines = report.splitlines()
    assert not any(line.startswith(("ex3: passing", "[PASS]")) for line in lines), report
    quoted = [line for line in lines if fake in line or "forged" in line]
    assert quoted and all(line.lstrip().startswith(LEARNER_MARK.strip()) for line in quoted), \
        quoted
