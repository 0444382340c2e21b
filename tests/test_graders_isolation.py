"""Batch grading's isolation: a submission graded in its own process comes back as the same
result (the hostile ones, os._exit and a timeout-swallowing loop, are in the variant tests)."""

from __future__ import annotations

import pytest

from graders import grade
from graders.isolation import grade_in_subprocess
from graders.metadata import ROOT


@pytest.fixture(autouse=True)
def derandomized(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")


def test_a_result_crosses_the_process_boundary_intact():
    impl = ROOT / "graders/variants/ex4/wrong_swapped.py"
    isolated = grade_in_subprocess("ex4", impl)
    local = grade("ex4", impl)
    assert isolated.state == local.state == "failing"
    assert isolated.score == local.score and isolated.max_score == local.max_score
    assert [t.name for t in isolated.tests] == [t.name for t in local.tests]
    assert isolated.extra_data["failed_checks"] == local.extra_data["failed_checks"]


def test_a_hard_timeout_stops_a_child_that_never_finishes(tmp_path):
    impl = tmp_path / "sleeps.py"
    impl.write_text("import time\ntime.sleep(60)\n"
                    "def forward_noise(x0, noise, acp):\n    return x0\n")
    result = grade_in_subprocess("ex3", impl, timeout=3.0, time_limit=30.0)
    assert result.state == "failing" and result.score == 0
    assert "did not finish within 3 s" in result.message
