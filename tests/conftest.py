"""Fixtures shared by the project's tests (the repository-root conftest.py is the learner's
`pytest -k EX` entry; this one serves `pytest tests` only).

Expensive things are made once per session and shared: the kill matrix of the stored
variants, graded once through the evaluator as the promotion gate grades it.
"""

from __future__ import annotations

import pytest

from tests import ROOT

__all__ = ["ROOT"]


@pytest.fixture(scope="session")
def kill_matrix() -> dict[str, object]:
    """{"ex3/wrong_swapped": VariantOutcome, ...}: every stored variant of ex3 and ex4, graded
    in one evaluator per exercise with the derandomized `ci` profile."""
    from graders.instructor.evidence import hypothesis_run
    from graders.metadata import get_exercise
    from graders.variants import find_variants, grade_variants, outcome_of
    outcomes = {}
    with hypothesis_run("ci"):
        for exercise_id in ("ex3", "ex4"):
            variants = find_variants(exercise_id)
            results = grade_variants(variants, get_exercise(exercise_id, ROOT))
            outcomes.update({f"{exercise_id}/{v.name}": outcome_of(v, r)
                             for v, r in zip(variants, results, strict=True)})
    return outcomes
