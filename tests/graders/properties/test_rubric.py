"""Points for understanding (graders/properties/rubric.py): a rubric that does not fit its
grader is refused, trivial and wrong answers earn nothing, a half-right answer earns what it
got right, and the examples are drawn from the key and the file, never fitted."""

from __future__ import annotations

import pytest

from graders.metadata import get_exercise
from graders.properties import rubric
from graders.properties.rubric import RubricError
from tests import ROOT

CHECKS = {"a": "check a", "b": "check b", "c": "check c"}


def _item(key, points, checks, needs=()):
    return {"item": key, "title": f"item {key}", "points": points, "checks": list(checks),
            "needs": list(needs)}


@pytest.mark.parametrize("declared, message", [
    ([_item("x", 3, ["a", "zz"])], "does not have: zz"),
    ([_item("x", 2, ["a", "b", "c"])], "add up to 2"),
    ([_item("x", 1, ["a"]), _item("y", 2, ["b", "c"], needs=["z"])], "not listed before"),
    ([_item("x", 3, ["a", "b"])], "checks no rubric item counts: c"),
    ([{**_item("x", 3, ["a", "b", "c"]), "pionts": 3}], "unknown keys"),
    ([_item("x", 0, ["a", "b", "c"])], "positive points"),
    ([], "non-empty list"),
])
def test_a_rubric_that_does_not_fit_its_grader_is_refused(declared, message):
    with pytest.raises(RubricError, match=message):
        rubric.items({"rubric": declared}, CHECKS, 3.0)


def test_an_item_counts_only_with_its_checks_and_the_items_it_builds_on():
    items = rubric.items({"rubric": [_item("core", 2, ["a"]), _item("more", 1, ["b", "c"],
                                                                    needs=["core"])]},
                         CHECKS, 3.0)
    earned = rubric.earned(items, {"a": "wrong", "b": None, "c": None})
    assert [(i.key, ok) for i, ok, _ in earned] == [("core", False), ("more", False)]
    assert "counts once this is right: item core" in earned[1][2]
    earned = rubric.earned(items, {"a": None, "b": None, "c": "wrong"})
    assert [ok for _, ok, _ in earned] == [True, False] and earned[1][2] == "wrong"
    assert rubric.items({}, CHECKS, 3.0)[0].points == 1.0   # no rubric: equal shares


def test_a_rubric_is_parsed_once_per_definition():
    """Asked again (each result, and the Gradescope runner per test), the same definition gives
    the same parsed items; another definition under the same exercise id (another root's copy)
    gives its own, and a refused one is refused every time."""
    meta = {"id": "exN", "rubric": [_item("core", 2, ["a"]), _item("more", 1, ["b", "c"])]}
    first, again = rubric.items(meta, CHECKS, 3.0), rubric.items(meta, CHECKS, 3.0)
    assert first == again and all(a is b for a, b in zip(first, again, strict=True))
    first.clear()                                   # a caller's list is its own
    assert len(rubric.items(meta, CHECKS, 3.0)) == 2
    other = {"id": "exN", "rubric": [_item("core", 1, ["a"]), _item("more", 2, ["b", "c"])]}
    assert [i.points for i in rubric.items(other, CHECKS, 3.0)] == [1.0, 2.0]
    assert [i.title for i in rubric.items(meta, {**CHECKS, "a": "renamed"}, 3.0)] \
        == ["item core", "item more"]
    for _ in range(2):
        with pytest.raises(RubricError, match="add up to 3"):
            rubric.items(meta, CHECKS, 4.0)


@pytest.mark.parametrize("exercise", ["ex3", "ex4"])
def test_the_shipped_rubrics_fit_their_graders(exercise):
    from graders.grading import suite_for
    found = get_exercise(exercise, ROOT)
    titles = {p.key: p.title for p in suite_for(found).properties}
    items = rubric.items(found.meta, titles, float(found.points))
    assert sum(i.points for i in items) == found.points
    assert all(i.why for i in items)    # each item says what it stands for


# Trivial and wrong answers, as stored variants: none earns more than nothing.
NOTHING = ["wrong_constant", "wrong_returns_x0", "wrong_reference_import", "wrong_swapped",
           "wrong_sign", "wrong_first_call", "wrong_after_1000_calls", "wrong_float_big_batch",
           "wrong_small_inputs_only"]
EX3_ONLY = ["wrong_stub_at_a_point", "wrong_early_noise", "wrong_late_noise",
            "wrong_one_minus_root"]
EX4_ONLY = ["wrong_clamped_long_schedule", "wrong_large_beta_capped", "wrong_ddim",
            "wrong_adds_noise"]


@pytest.mark.child
@pytest.mark.parametrize("case", [f"ex3/{v}" for v in NOTHING if v != "wrong_returns_x0"]
                         + [f"ex3/{v}" for v in EX3_ONLY]
                         + [f"ex4/{v}" for v in NOTHING]
                         + [f"ex4/{v}" for v in EX4_ONLY])
def test_a_trivial_or_wrong_answer_earns_nothing(kill_matrix, case):
    result = kill_matrix[case].result
    assert result.state == "failing" and result.score == 0, result.report()


@pytest.mark.child
@pytest.mark.parametrize("case, points", [
    ("ex3/wrong_math_sqrt", 5),   # right for one acp at a time: the batch item alone is lost
    ("ex3/wrong_in_place", 5),    # right values, inputs overwritten: the clean-function item
    ("ex4/wrong_in_place", 6),
    ("ex3/solution", 6), ("ex4/solution", 7)])
def test_a_half_right_answer_earns_what_it_got_right(kill_matrix, case, points):
    assert kill_matrix[case].result.score == points


@pytest.mark.child
def test_every_correct_variant_gets_full_marks(kill_matrix):
    full = {o.variant.name: o.result.score == o.result.max_score
            for o in kill_matrix.values() if o.variant.kind in ("correct", "solution")}
    assert full and all(full.values()), full


@pytest.mark.child
def test_the_examples_come_from_the_key_and_the_file(tmp_path, monkeypatch):
    """The same file and key draw the same examples (the same verdict every run); another key
    or another byte of the file draws others, so no file can be fitted to the draws."""
    from graders.evaluator.process import Evaluator
    from graders.profiles import GRADING_EXAMPLES, KEY_ENV
    from graders.properties.suite import _seed_key
    exercise = get_exercise("ex3", ROOT)
    one, two = tmp_path / "one.py", tmp_path / "two.py"
    one.write_text("def forward_noise(x0, noise, acp):\n    return x0\n")
    two.write_text("def forward_noise(x0, noise, acp):\n    return x0 \n")
    with Evaluator({"one.py": one, "two.py": two}, sandbox=False) as ev:
        monkeypatch.delenv(KEY_ENV, raising=False)
        public = _seed_key(exercise, ev, "one.py")
        assert public == _seed_key(exercise, ev, "one.py")
        assert public != _seed_key(exercise, ev, "two.py")
        monkeypatch.setenv(KEY_ENV, "a course key of at least thirty-two characters")
        assert _seed_key(exercise, ev, "one.py") != public
    assert GRADING_EXAMPLES["learner"] == GRADING_EXAMPLES["ci"]   # one profile grades


def test_grade_dir_and_the_bundle_use_the_courses_own_key(tmp_path, monkeypatch):
    from graders.profiles import KEY_ENV, KEY_FILE, grading_key, use_course_key
    # set (to the public key's empty value) rather than deleted: monkeypatch then restores
    # the variable that use_course_key writes below, and no later test grades with it
    monkeypatch.setenv(KEY_ENV, "")
    assert grading_key() == "public"
    path = use_course_key(tmp_path)
    key = (tmp_path / KEY_FILE).read_text().strip()
    assert path.endswith(KEY_FILE) and len(key) == 64 and grading_key() == key
    assert (tmp_path / KEY_FILE).stat().st_mode & 0o077 == 0
    use_course_key(tmp_path)
    assert grading_key() == key                         # made once, then kept
