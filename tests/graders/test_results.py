"""graders.results: states stay distinct, outputs stay bounded, Gradescope JSON is honest."""

from __future__ import annotations

import json

import pytest

from graders.results import (
    STATES,
    TEST_OUTPUT_LIMIT,
    ExerciseResult,
    TestResult,
    gradescope_results,
    json_safe,
)


def result(state: str, scores: list[float], **kw) -> ExerciseResult:
    tests = [TestResult(f"check {i}", s, 1.0, "passed" if s == 1.0 else "failed",
                        "" if s == 1.0 else "why it failed") for i, s in enumerate(scores)]
    return ExerciseResult("ex3", state, tests, {"note": 1}, "a message", "Title", "bughunt",
                          float(len(scores)), **kw)


def test_only_passing_and_checked_are_complete_and_exit_codes_follow():
    codes = {s: result(s, [0.0]).exit_code for s in STATES}
    assert codes == {"not_attempted": 1, "failing": 1, "passing": 0, "predicted": 1,
                     "checked": 0, "error": 2}
    assert not result("not_attempted", [1.0, 1.0]).passed  # held checks are no completion


def test_unknown_states_and_statuses_are_refused():
    with pytest.raises(ValueError):
        ExerciseResult("ex3", "ok", [])
    with pytest.raises(ValueError):
        TestResult("t", 0.0, 1.0, "skipped")


def test_outputs_are_bounded():
    test = TestResult("t", 0.0, 1.0, "failed", "x" * 1_000_000)
    assert len(test.output) < TEST_OUTPUT_LIMIT + 100
    assert "more characters not shown" in test.output


def test_report_names_state_score_and_each_check():
    text = result("failing", [1.0, 0.0]).report()
    assert "ex3: failing, 1 of 2 rubric items earned (1/2 points)" in text
    assert "[PASS] check 0" in text and "[FAIL] check 1" in text and "why it failed" in text


def test_gradescope_json_has_the_schema_and_honest_totals():
    done = result("passing", [1.0, 1.0])
    broken = ExerciseResult("ex4", "error", [], {}, "the grader broke", "T4", "completion", 7.0)
    data = gradescope_results([done, broken])
    assert set(data) >= {"score", "max_score", "output", "tests", "extra_data"}
    assert data["score"] == 2.0 and data["max_score"] == 9.0  # the broken one still counts
    for test in data["tests"]:
        assert set(test) >= {"name", "score", "max_score", "status", "output"}
        assert test["status"] in ("passed", "failed")
    assert [t["name"] for t in data["tests"]] == ["ex3: check 0", "ex3: check 1", "ex4: T4"]
    assert data["extra_data"]["ex3"] == {"state": "passing", "kind": "bughunt", "note": 1}
    assert data["extra_data"]["ex4"]["state"] == "error"
    assert "1 of 2 exercises complete" in data["output"]
    json.dumps(data)


def test_whatever_a_result_holds_goes_out_as_strict_json():
    forged = result("checked", [1.0])
    forged.extra_data.update(
        answer="because \ud800",                              # a lone surrogate
        numbers={"ring": float("nan"), "up": float("inf"), "down": -float("inf"), "ok": 0.5},
        deep=json.loads("[" * 900 + "]" * 900),                # what a record may nest
        many=list(range(5000)), long="x" * 200_000)
    forged.message = "folder mallory\udcfe"                   # an undecodable file name
    data = gradescope_results([forged])

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} is not JSON")
    text = json.dumps(data, ensure_ascii=False)
    assert json.loads(text.encode("utf-8"), parse_constant=refuse) == data
    extra = data["extra_data"]["ex3"]
    assert extra["answer"] == "because \\ud800"               # written out, six characters
    assert extra["numbers"] == {"ring": "nan", "up": "inf", "down": "-inf", "ok": 0.5}
    assert len(extra["many"]) == 1001 and extra["many"][-1] == "… 4,000 more items not shown"
    assert len(extra["long"]) < 50_100 and "150,000 more characters not shown" in extra["long"]
    level = extra["deep"]
    for _ in range(100):
        if not isinstance(level, list):
            break
        level = level[0]
    assert level == "[nested too deeply: not shown]"
    # a real result is far inside the bounds: unchanged
    plain = gradescope_results([result("failing", [1.0, 0.0])])
    assert json_safe(plain) == plain


def test_round_trip():
    original = result("failing", [1.0, 0.0], next_step="fix it")
    again = ExerciseResult.from_dict(json.loads(json.dumps(original.to_dict())))
    assert again == original and again.score == 1.0
