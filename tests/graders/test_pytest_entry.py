"""The learner's entry, `pytest -k ex3` at the root: one item per exercise, selected by id from
suggested/ or promoted/, failing (never skipping) until the exercise is complete; `pytest tests`
never collects the learner's files."""

from __future__ import annotations

import shutil
import tomllib

import pytest
from hypothesis import settings

# Imported here, before any in-process pytester run: pytester restores sys.modules after each
# run, and torch's C extension cannot be imported a second time in one process.
import graders.properties.forward_noise  # noqa: F401
import graders.properties.reverse_step  # noqa: F401
from tests import ROOT

pytest_plugins = ("pytester",)

EX3 = "ex3_bughunt_forward_noise.py"
EX4 = "ex4_completion_reverse_step.py"


@pytest.fixture(autouse=True)
def derandomized(monkeypatch):
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "ci")


def solved(name: str, solution: str) -> str:
    """The exercise file with its function replaced by a variant's (metadata kept)."""
    text = (ROOT / "exercises/suggested" / name).read_text()
    body = (ROOT / solution).read_text()
    return text[:text.index("\ndef ")] + "\n" + body[body.index("\ndef "):]


@pytest.fixture(autouse=True)
def keep_hypothesis_profile():
    """The inner runs' conftest loads the HYPOTHESIS_PROFILE profile for the whole process:
    put the outer session's back afterwards."""
    before = settings.get_current_profile_name()
    yield
    settings.load_profile(before)


@pytest.fixture
def repo(pytester: pytest.Pytester) -> pytest.Pytester:
    pytester.makepyprojecttoml('[tool.pytest.ini_options]\naddopts = "-p no:cacheprovider"\n'
                               'testpaths = ["exercises"]\n')
    shutil.copy(ROOT / "conftest.py", pytester.path / "conftest.py")
    folder = pytester.path / "exercises" / "suggested"
    folder.mkdir(parents=True)
    (pytester.path / "exercises" / "promoted").mkdir()
    (folder / EX3).write_text(solved(EX3, "exercises/solutions/ex3/solution.py"))
    shutil.copy(ROOT / "exercises/suggested" / EX4, folder / EX4)
    return pytester


@pytest.mark.child
def test_k_selects_exactly_one_exercise_and_a_solved_one_passes(repo):
    result = repo.runpytest("-k", "ex3")
    result.assert_outcomes(passed=1, deselected=1)
    result.stdout.fnmatch_lines([
        "*exercises/suggested/ex3_bughunt_forward_noise.py .*",
        "*= exercises =*",
        "ex3: passing, 3 of 3 rubric items earned (6/6 points)",
        "  Reminder: Why does the training loss still fall*WHY_LOSS_FALLS*",  # still shown
    ])


@pytest.mark.child
def test_a_stub_fails_with_the_report_and_is_never_a_skip(repo):
    result = repo.runpytest("-k", "ex4")
    result.assert_outcomes(failed=1, deselected=1)
    result.stdout.fnmatch_lines([
        "*ex4: not attempted (0/7 points)*",
        "*raises NotImplementedError*",
        "Next: edit exercises/suggested/ex4_completion_reverse_step.py, then run:  pytest -k ex4",
        "FAILED exercises/suggested/ex4_completion_reverse_step.py::ex4 - ex4: not att*",
    ])
    assert "skipped" not in result.stdout.str()
    assert "Traceback" not in result.stdout.str()


@pytest.mark.child
def test_a_promoted_exercise_is_found_by_the_same_command(repo):
    src = repo.path / "exercises/suggested" / EX3
    src.rename(repo.path / "exercises/promoted" / EX3)
    result = repo.runpytest("-k", "ex3")
    result.assert_outcomes(passed=1, deselected=1)
    result.stdout.fnmatch_lines(["*exercises/promoted/ex3_bughunt_forward_noise.py .*"])


@pytest.mark.child
def test_an_exercise_in_both_folders_fails_clearly(repo):
    shutil.copy(repo.path / "exercises/suggested" / EX3, repo.path / "exercises/promoted" / EX3)
    result = repo.runpytest("-k", "ex3")
    assert result.ret == 1
    result.stdout.fnmatch_lines(["*ex3 exists twice*keep one*"])
    assert "Traceback" not in result.stdout.str()


def test_the_project_tests_do_not_collect_the_learner_files(repo):
    repo.makepyfile(**{"tests/test_something": "def test_ok():\n    pass\n"})
    result = repo.runpytest("tests", "--collect-only", "-q")
    assert "exercises/" not in result.stdout.str()
    result.stdout.fnmatch_lines(["tests/test_something.py::test_ok"])


def test_the_repository_configuration_points_bare_pytest_at_the_exercises():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert config["testpaths"] == ["exercises"]
    assert config["pythonpath"] == ["."]
    assert config["addopts"] == "-p no:cacheprovider -p no:anyio"   # neither is used here
    assert "graders.pytest_plugin" in (ROOT / "conftest.py").read_text()


def test_k_with_an_id_never_takes_the_ids_it_prefixes(repo):
    """`-k ex3` matches "ex30" too as a substring; the learner asked for ex3 alone."""
    folder = repo.path / "exercises" / "suggested"
    text = (ROOT / "exercises/suggested" / EX3).read_text().replace('"id": "ex3"', '"id": "ex30"')
    (folder / "ex30_bughunt_forward_noise.py").write_text(text)
    result = repo.runpytest("--collect-only", "-q", "-k", "ex3")
    nodes = [line for line in result.outlines if "::" in line]
    assert nodes == [f"exercises/suggested/{EX3}::ex3"], result.outlines
    result = repo.runpytest("--collect-only", "-q", "-k", "ex30")
    assert [line for line in result.outlines if "::" in line] == [
        "exercises/suggested/ex30_bughunt_forward_noise.py::ex30"]
