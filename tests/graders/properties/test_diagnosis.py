"""The diagnosis table both property graders share (graders/properties/common.py): a row names a
misconception only when its pattern is seen in what the function does, never because of which
checks failed; a stop row names none. The stored variants' declared diagnoses are checked by
the kill matrix (test_variants.py); here, the rule that no right function is ever named."""

from __future__ import annotations

import pytest

from graders.authoring.variants import find_variants
from graders.evaluator.process import Evaluator
from graders.grading import suite_for
from graders.metadata import get_exercise
from graders.properties.common import NO_ANSWER, Misconception, at_point, first_misconception
from tests import ROOT


def test_the_first_row_that_matches_names_it_and_a_stop_row_names_none():
    table = (Misconception(lambda n: n < 0, "negative"),
             Misconception(lambda n: n == 0, ""),                    # stop: nothing to name
             Misconception(lambda n: n < 10, lambda n: f"small: {n}"),
             Misconception(lambda n: True, "anything"))
    assert first_misconception(table, -1) == "negative"
    assert first_misconception(table, 0) is None
    assert first_misconception(table, 3) == "small: 3"
    assert first_misconception(table[:1], 5) is None


def test_a_row_on_the_weights_at_a_point_needs_weights_that_are_wrong_there():
    class Seen:
        point = None
    row = at_point(lambda p: True, "named")
    for point in (None, NO_ANSWER):   # right there, or nothing to read
        Seen.point = point
        assert not row.pattern(Seen)
    Seen.point = (0.5, 0.5)
    assert row.pattern(Seen) and row.text(Seen) == "named"


@pytest.mark.child
@pytest.mark.parametrize("exercise_id", ["ex3", "ex4"])
def test_a_right_function_is_named_nothing_whatever_the_checks_say(exercise_id):
    """Told that every check failed (the most a failure pattern could suggest), the diagnosis
    of the solution and of every correct variant still names nothing: each row needs its
    pattern seen in the function's own answers."""
    exercise = get_exercise(exercise_id, ROOT)
    suite = suite_for(exercise)
    right = [v for v in find_variants(exercise_id) if v.kind in ("solution", "correct")]
    assert len(right) >= 6
    every_check = {p.key for p in suite.properties}
    with Evaluator({f"{v.name}.py": v.path for v in right}, sandbox=False) as evaluator:
        for v in right:
            learner = evaluator.load(f"{v.name}.py", suite.function, suite.params,
                                     display=v.name, call_limit=5.0)
            for failed in (every_check, {"broadcasts"}, {"agrees_with_reference"}):
                assert suite.diagnose(learner, failed) == [], (v.name, sorted(failed))
