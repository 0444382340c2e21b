"""The Hypothesis profiles: `ci` is reproducible and writes nothing; grading settings are quiet
and derive from the profile HYPOTHESIS_PROFILE names."""

from __future__ import annotations

import pytest
from hypothesis import Phase, Verbosity, settings

from graders.profiles import (
    GRADING_EXAMPLES,
    ProfileError,
    activate_from_env,
    grading_settings,
    profile_name,
    stable_seed,
)


def test_ci_profile_is_derandomized_without_a_database():
    ci = settings.get_profile("ci")  # the project's own Hypothesis tests under CI
    assert ci.derandomize is True and ci.database is None and ci.deadline is None
    for name in ("learner", "thorough"):
        assert settings.get_profile(name).database is None


def test_grading_settings_follow_the_chosen_profile(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")
    s = grading_settings()
    assert s.max_examples == GRADING_EXAMPLES["ci"] and s.database is None
    assert s.verbosity == Verbosity.quiet and not s.report_multiple_bugs
    assert Phase.shrink in s.phases and Phase.explain not in s.phases
    assert grading_settings(0.5).max_examples == GRADING_EXAMPLES["ci"] // 2
    monkeypatch.delenv("HYPOTHESIS_PROFILE")
    assert profile_name() == "learner"
    assert grading_settings().max_examples == GRADING_EXAMPLES["learner"]


def test_grading_is_seeded_by_exercise_version_except_when_thorough(monkeypatch):
    from graders.profiles import seeded
    for name in ("learner", "ci"):
        monkeypatch.setenv("HYPOTHESIS_PROFILE", name)
        assert stable_seed("ex3:v1:linear") == stable_seed("ex3:v1:linear") is not None
        assert stable_seed("ex3:v1:linear") != stable_seed("ex3:v2:linear")
        with seeded(7):  # the promotion gate's seeds
            at_seven = stable_seed("ex3:v1:linear")
            with seeded(8):
                assert stable_seed("ex3:v1:linear") not in (at_seven, None)
            assert stable_seed("ex3:v1:linear") == at_seven
        assert at_seven != stable_seed("ex3:v1:linear")
        plain = stable_seed("ex3:v1:linear")
        with seeded(None):
            assert stable_seed("ex3:v1:linear") == plain
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "thorough")
    assert stable_seed("ex3:v1:linear") is None


@pytest.mark.child
def test_the_same_file_gets_the_same_verdict_and_report_every_run(monkeypatch):
    from graders import grade
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "learner")
    path = "exercises/solutions/ex4/correct_epsilon_algorithm2.py"
    first = grade("ex4", path)
    assert first.state == "passing"
    assert grade("ex4", path).report() == first.report()
    wrong = "exercises/solutions/ex4/wrong_acp_for_prev.py"
    assert grade("ex4", wrong).report() == grade("ex4", wrong).report()


def test_an_unknown_profile_is_refused_by_name(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "nope")
    with pytest.raises(ProfileError, match="'nope' is not a registered Hypothesis profile"):
        grading_settings()


def test_activate_from_env_loads_the_profile_for_the_session(monkeypatch):
    before = settings.get_current_profile_name()
    try:
        monkeypatch.setenv("HYPOTHESIS_PROFILE", "thorough")
        assert activate_from_env() == "thorough"
        assert settings.get_current_profile_name() == "thorough"
        assert settings().max_examples == settings.get_profile("thorough").max_examples
        monkeypatch.delenv("HYPOTHESIS_PROFILE")
        assert activate_from_env() is None
    finally:
        settings.load_profile(before)


DRAWS = """
import sys
sys.path.insert(0, sys.argv[1])
if sys.argv[2] == "graders":
    import graders.profiles  # noqa: F401
import local_constants  # noqa: F401  a local module holding one distinctive constant
from hypothesis import given, seed, settings, strategies as st
drawn = []

@seed(1)
@settings(max_examples=300, database=None)
@given(st.floats(allow_nan=False))
def draw(x):
    drawn.append(x)

draw()
print(sum(x == 7357.25 for x in drawn))
"""


def test_cases_come_from_the_strategies_not_from_the_loaded_modules_constants(tmp_path):
    """Hypothesis draws literal constants of the loaded local modules; the graders turn that
    off, so the cases (and the verdict) cannot depend on which modules happen to be loaded."""
    import subprocess
    import sys

    from tests import ROOT
    (tmp_path / "local_constants.py").write_text("MAGIC = 7357.25\n")
    counts = {}
    for mode in ("plain", "graders"):
        (tmp_path / mode).mkdir()
        done = subprocess.run([sys.executable, "-c", DRAWS, str(tmp_path), mode],
                              cwd=tmp_path / mode,
                              env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)},
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        counts[mode] = int(done.stdout)
    assert counts["plain"] > 0, "plain Hypothesis no longer draws module constants: drop the fix"
    assert counts["graders"] == 0
    assert not (tmp_path / "graders" / ".hypothesis").exists()  # nothing cached in the cwd
