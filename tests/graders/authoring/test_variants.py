"""The proof that the ex3/ex4 graders judge behaviour: the reference solution passes, the shipped
stub is not attempted, every wrong variant fails on the checks it declares, every correct but
different implementation passes. Derandomized (the `ci` profile) whatever the environment says,
so the kill matrix is the same on every machine and every run."""

from __future__ import annotations

import pytest

from graders import grade
from graders.authoring.variants import check_variant, find_variants
from graders.metadata import get_exercise

EXERCISES = ("ex3", "ex4")
ALL = [v for ex in EXERCISES for v in find_variants(ex)]


@pytest.fixture(autouse=True)
def derandomized(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")


@pytest.mark.parametrize("exercise_id", EXERCISES)
def test_each_exercise_has_enough_variants(exercise_id):
    variants = find_variants(exercise_id)
    kinds = [v.kind for v in variants]
    assert kinds.count("solution") == 1
    assert kinds.count("wrong") >= 12
    assert kinds.count("correct") >= 5
    for v in variants:
        if v.kind in ("solution", "correct"):
            assert v.expect == "pass"
        if v.kind == "wrong":   # each declares how it fails and what it is diagnosed as
            assert v.expect == "fail" and v.killed_by and v.misconception is not None, v.name


@pytest.mark.child
@pytest.mark.parametrize("exercise_id", EXERCISES)
def test_the_shipped_stub_is_not_attempted_and_earns_nothing(exercise_id):
    result = grade(exercise_id)
    assert result.state == "not_attempted"
    assert result.score == 0 and not result.passed and result.exit_code == 1
    assert result.max_score == get_exercise(exercise_id).points


@pytest.mark.child
@pytest.mark.parametrize("variant", ALL, ids=[f"{v.exercise}-{v.name}" for v in ALL])
def test_variant_is_graded_as_it_declares(variant, kill_matrix):
    outcome = kill_matrix[f"{variant.exercise}/{variant.name}"]
    assert outcome.ok, f"{variant.name}: {outcome.problems}\n{outcome.result.report()}"
    result = outcome.result
    if variant.expect == "pass":
        assert result.score == result.max_score and result.passed
    else:
        assert not result.passed and result.score < result.max_score
        assert result.state in ("failing", "not_attempted")


@pytest.mark.child
def test_the_ex3_stub_shows_its_clues_and_is_kept_apart_from_a_wrong_fix():
    stub = grade("ex3")
    failed = stub.extra_data["failed_checks"]
    assert "unit_power" in failed and "agrees_with_reference" in failed
    assert "endpoints" not in failed  # the seeded bug is right at both ends: a clue
    assert stub.extra_data.get("untouched") is True
    wrong = check_variant(next(v for v in find_variants("ex3") if v.name == "wrong_math_sqrt"))
    # (graded on its own here, in its own evaluator, as `check --impl` grades it)
    assert wrong.result.state == "failing" and wrong.result.score == 5  # partial credit
