"""The learner's loop (graders/learner.py, graders/terminal.py, and the commands around them):
the chapter's list with missing files and look-alike copies named, the verdict cache behind a
fast `status`, the step after a pass, run's note when the toy cannot see a bug, watch mode,
plain-text math, one reason said once, an empty `-k` selection, and a closed pipe."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import pytest

from graders import cli, cli_learner, learner, verdicts
from graders.results import ExerciseResult, TestResult
from graders.terminal import latex_to_text, plain_math, reason_once
from tests import ROOT

EX3 = "exercises/suggested/ex3_bughunt_forward_noise.py"
EX4 = "exercises/suggested/ex4_completion_reverse_step.py"
SHIPPED_BUG = "(1 - acp) * noise"
THE_FIX = "(1 - acp) ** 0.5 * noise"


@pytest.fixture(autouse=True)
def private_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test's learner state (hints, predictions, verdicts) in its own folder."""
    state = tmp_path / "state"
    monkeypatch.setenv("Z2R_STATE_DIR", str(state))
    monkeypatch.delenv("HYPOTHESIS_PROFILE", raising=False)   # the learner's own profile
    return state


@pytest.fixture
def course(tmp_path: Path) -> Path:
    """A learner's checkout: the chapter, the exercises, the pytest entry, committed to git."""
    tree = tmp_path / "course"
    for name in ("chapter", "exercises"):
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("conftest.py", "pyproject.toml"):
        shutil.copy(ROOT / name, tree / name)
    git = ["git", "-C", str(tree), "-c", "user.email=l@example.org", "-c", "user.name=l"]
    subprocess.run([*git[:3], "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "the course"], check=True)
    return tree


def main(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def fix_ex3(tree: Path, answer: str = "") -> Path:
    path = tree / EX3
    text = path.read_text()
    assert SHIPPED_BUG in text
    text = text.replace(SHIPPED_BUG, THE_FIX)
    if answer:
        text = text.replace('WHY_LOSS_FALLS = ""', f"WHY_LOSS_FALLS = {answer!r}")
    path.write_text(text)
    return path


def env_for(tree: Path, state: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "Z2R_STATE_DIR": str(state),
            "PYTHONDONTWRITEBYTECODE": "1"}


# ---- the chapter's list ----------------------------------------------------------------------
def test_the_chapter_lists_every_exercise_of_the_checkout_with_a_page_section():
    """chapter.toml's [[exercises]] is the list `status` keeps when a file is gone: it must
    name every exercise of the course by its file, and a heading the page really has."""
    listed = tomllib.loads((ROOT / "chapter/chapter.toml").read_text())["exercises"]
    from graders.metadata import find_exercises
    found = find_exercises(ROOT)
    assert [(e["id"], e["file"]) for e in listed] == [(e.id, e.path.name) for e in found]
    headings = {line.lstrip("#").strip() for line in
                (ROOT / "chapter/chapter.md").read_text().splitlines() if line.startswith("#")}
    assert all(e["section"] in headings for e in listed), listed


@pytest.mark.child
def test_a_deleted_file_is_missing_with_the_command_that_restores_it(course, capsys):
    (course / EX3).unlink()
    shutil.copy(ROOT / EX3, course / "exercises" / "ex3_bughunt_forward_noise.py")  # misplaced
    code, out, _ = main(["--root", str(course), "status"], capsys)
    assert code == 1
    row = next(line for line in out.splitlines() if line.startswith("ex3"))
    assert "missing" in row and f"git checkout HEAD -- {EX3}" in row
    assert "0 of 4 exercises complete. Missing: ex3" in out      # four, not "3 of 3"
    assert "exercises/ex3_bughunt_forward_noise.py" in out       # the copy is named
    code, out, err = main(["--root", str(course), "check", "ex3"], capsys)
    assert code == 1 and f"Restore it:  git checkout HEAD -- {EX3}" in out
    assert "no exercise 'ex3'" not in out + err and "ex3 missing" in out
    code, _, err = main(["--root", str(course), "hint", "ex3"], capsys)
    assert code == 2 and f"git checkout HEAD -- {EX3}" in err
    subprocess.run(f"git checkout HEAD -- {EX3}", shell=True, cwd=course, check=True)
    assert (course / EX3).read_bytes() == (ROOT / EX3).read_bytes()   # the command works


@pytest.mark.child
def test_a_fixed_copy_beside_the_untouched_stub_is_named(course, capsys):
    fix_ex3(course)
    copy = course / "exercises/suggested/ex3_bughunt_forward_noise (1).py"
    (course / EX3).rename(copy)
    shutil.copy(ROOT / EX3, course / EX3)      # the stub is back; the fix sits in the download
    code, out, _ = main(["--root", str(course), "status"], capsys)
    assert code == 1 and "not attempted" in out
    assert "ex3: Found what looks like a copy: exercises/suggested/ex3_bughunt_forward_noise " \
           "(1).py" in out
    assert "python -m graders check ex3 --impl" in out


# ---- the verdict cache ------------------------------------------------------------------------
@pytest.mark.child
def test_status_regrades_only_what_changed(course, capsys, monkeypatch, private_state):
    graded: list[str] = []
    real = cli_learner._grade

    def counting(exercise, impl, time_limit):  # a spy: the real grading, counted
        graded.append(exercise.id)
        return real(exercise, impl, time_limit)

    monkeypatch.setattr(cli_learner, "_grade", counting)
    first = main(["--root", str(course), "status"], capsys)
    assert sorted(graded) == ["ex3", "ex4"]
    again = main(["--root", str(course), "status"], capsys)
    assert sorted(graded) == ["ex3", "ex4"] and again == first       # nothing regraded
    assert (private_state / "verdicts" / "ex3.json").is_file()
    fix_ex3(course)
    code, out, _ = main(["--root", str(course), "status"], capsys)
    assert graded[2:] == ["ex3"] and "ex3  bughunt     passing" in out   # only the edited one
    # a broken cache file is graded around, never trusted or fatal
    (private_state / "verdicts" / "ex4.json").write_text("{not json")
    main(["--root", str(course), "status"], capsys)
    assert graded[3:] == ["ex4"]


def test_a_verdict_is_kept_under_the_files_bytes_and_the_graders_version(course, monkeypatch):
    from graders.metadata import get_exercise
    exercise = get_exercise("ex3", course)
    result = ExerciseResult("ex3", "failing", [TestResult("t", 0, 6, "failed", "x")])
    verdicts.remember(exercise, result)
    assert verdicts.cached(exercise)["state"] == "failing"
    (course / EX3).write_text((course / EX3).read_text() + "\n# an edit\n")
    assert verdicts.cached(exercise) is None                       # other bytes
    verdicts.remember(exercise, result)
    assert verdicts.cached(exercise)["state"] == "failing"
    with monkeypatch.context() as patch:                          # other graders
        patch.setattr(verdicts, "grader_version", lambda: "another version of the graders")
        assert verdicts.cached(exercise) is None
    verdicts.remember(exercise, ExerciseResult("ex3", "error", []))  # an error is not kept
    assert verdicts.cached(exercise)["state"] == "failing"
    monkeypatch.setenv("HYPOTHESIS_PROFILE", "thorough")          # random: never kept
    assert verdicts.cached(exercise) is None


@pytest.mark.child   # `status` grades in a `python -c` process the guard does not read
def test_status_answers_from_the_cache_in_a_fresh_process(course, private_state):
    """The learner's command itself: a second `status` in a new process grades nothing (its
    evaluator would import torch: the process's modules say whether it did)."""
    probe = ("import sys, runpy; sys.argv = ['graders', 'status']\n"
             "try:\n    runpy.run_module('graders', run_name='__main__')\n"
             "except SystemExit as end:\n"
             "    print('TORCH' if 'torch' in sys.modules else 'NO-TORCH', end.code)\n")
    env = env_for(course, private_state)
    runs = [subprocess.run([sys.executable, "-c", probe], cwd=course, env=env,
                           capture_output=True, text=True, timeout=300) for _ in range(2)]
    assert runs[0].stdout.strip().endswith("TORCH 1"), runs[0].stderr
    assert runs[1].stdout.strip().endswith("NO-TORCH 1"), runs[1].stderr
    assert runs[0].stdout.splitlines()[:5] == runs[1].stdout.splitlines()[:5]


# ---- the step after a pass --------------------------------------------------------------------
@pytest.mark.child
def test_a_pass_shows_the_model_answer_and_the_next_exercise(course, capsys):
    fix_ex3(course, "the network still learns to predict the noise")
    code, out, _ = main(["--root", str(course), "check", "ex3"], capsys)
    assert code == 0 and "ex3: passing" in out
    assert "Your answer: the network still learns to predict the noise" in out
    model = learner.find_entry(ROOT, "ex3").exercise.reflection["model_answer"]
    assert "A model answer: " + " ".join(model.split()) in out
    assert "Next: ex4 — Complete the reverse step" in out
    assert "#the-method-noise-schedule-forward-process-denoiser-reverse-loop" in out
    assert "pytest -k ex4" in out


def test_the_last_pass_shows_the_chapters_total_and_how_to_hand_in():
    entries = learner.chapter_exercises(ROOT)
    rows = [learner.Standing(e, "checked" if e.exercise.kind == "predict" else "passing",
                             e.exercise.points, e.exercise.points, "") for e in entries]
    text = learner.after_pass(ROOT, rows, "ex4")
    assert text.startswith("Chapter complete: 15/15 points (ex1 1/1, ex2 1/1, ex3 6/6, ex4 7/7)")
    assert "python -m graders submit" in text
    rows[1] = learner.Standing(entries[1], "predicted", 0.0, 1.0, "")
    text = learner.after_pass(ROOT, rows, "ex4")   # wraps round to what is left
    assert "3 of 4 exercises complete. Next: ex2" in text and "Chapter complete" not in text


def test_every_reflection_has_a_model_answer():
    for entry in learner.chapter_exercises(ROOT):
        spec = entry.exercise.reflection
        if spec is not None:
            assert len(spec.get("model_answer", "").split()) > 30, entry.id


# ---- run: when the toy cannot see the bug -----------------------------------------------------
@pytest.mark.child
def test_run_says_the_toy_cannot_see_a_bug_the_checks_see(course, capsys):
    """The shipped ex3 bug keeps its ring (about 0.98 against the reference's 0.96)."""
    code, out, _ = main(["--root", str(course), "run", "ex3"], capsys)
    assert code == 0, out
    assert "The toy cannot see this bug" in out and "The checks can" in out
    from graders.experiment import toy_is_blind
    ring = {"ring_hit": 0.96, "modes_covered": 8}
    assert toy_is_blind({"state": "passing"}, {"reference": ring, "yours": ring}) == ""
    assert toy_is_blind({"state": "failing"}, {"reference": ring,
                                                "yours": {"ring_hit": 0.5,
                                                          "modes_covered": 8}}) == ""
    assert "as good as" in toy_is_blind({"state": "failing", "summary": "s"},
                                        {"reference": ring, "yours": ring}, "ex4")


def test_ex4s_prompt_says_the_toy_cannot_tell_as_ex3s_does():
    from graders.metadata import get_exercise
    assert "python -m graders run ex3" in get_exercise("ex3", ROOT).prompt
    prompt = get_exercise("ex4", ROOT).prompt
    assert "python -m graders run ex4" in prompt and "the checks test the function" in prompt


# ---- watch --------------------------------------------------------------------------------------
@pytest.mark.child
def test_watch_regrades_the_saved_file_and_ends_cleanly_on_ctrl_c(course, private_state):
    proc = subprocess.Popen([sys.executable, "-m", "graders", "watch", "ex3", "--interval",
                             "0.2"], cwd=course, env=env_for(course, private_state),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()

    def wait_for(text: str, after: int = 0, timeout: float = 300) -> int:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            found = [i for i, line in enumerate(list(lines)) if i >= after and text in line]
            if found:
                return found[0]
            assert proc.poll() is None, "".join(lines)
            time.sleep(0.2)
        raise AssertionError(f"no {text!r} within {timeout} s:\n" + "".join(lines))

    try:
        first = wait_for("ex3: not attempted")            # graded once at the start
        fix_ex3(course)
        passed = wait_for("ex3: passing", first)           # the save was seen and regraded
        wait_for("Next: ex4", passed)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(timeout=10)
    text = "".join(lines)
    assert "Stopped watching." in text and "Traceback" not in text
    assert text.count("grading ex3") == 2


# ---- terminal text ---------------------------------------------------------------------------
def test_math_prints_as_plain_text():
    assert latex_to_text(r"\bar\alpha_t") == "ᾱ_t"
    assert latex_to_text(r"\bar\alpha_{t-1}") == "ᾱ_(t-1)"
    assert latex_to_text(r"\frac{\beta_t}{1 - \bar\alpha_t}") == "β_t/(1 - ᾱ_t)"
    assert latex_to_text(r"\sqrt{1 - \beta_t}") == "√(1 - β_t)"
    assert plain_math("set $Z2R_ROOT, pay $5 and $6") == "set $Z2R_ROOT, pay $5 and $6"
    quoted = "  |     return '$x_t$'"
    assert plain_math(f"$x_t$ here\n{quoted}") == f"x_t here\n{quoted}"
    from graders.metadata import get_exercise
    for exercise in (get_exercise("ex3", ROOT), get_exercise("ex4", ROOT)):
        for text in (exercise.prompt, exercise.hint):
            shown = plain_math(text)
            assert "$" not in shown and "\\" not in shown, shown
    assert "μ̃_t = (β_t √ᾱ_(t-1))/(1 - ᾱ_t) x_0" in plain_math(get_exercise("ex4", ROOT).prompt)


def test_hint_prints_no_latex(course, capsys):
    code, out, _ = main(["--root", str(course), "hint", "ex4"], capsys)
    assert code == 0 and "α_t = 1 - β_t" in out and "$" not in out and "\\" not in out


@pytest.mark.child
def test_a_syntax_error_is_reported_once(course, capsys):
    path = course / EX3
    path.write_text(path.read_text().replace(SHIPPED_BUG, SHIPPED_BUG + ")"))
    code, out, _ = main(["--root", str(course), "check", "ex3"], capsys)
    assert code == 1 and "does not parse" in out
    assert out.count("unmatched ')'") == 1, out
    assert "not run (the reason is above)" in out
    result = ExerciseResult("ex9", "failing", [
        TestResult("a", 0, 1, "failed", "one: not run: boom\ntwo: not run: boom"),
        TestResult("b", 0, 1, "failed", "three: not run: boom")], message="cannot: boom")
    assert reason_once(result).report().count("boom") == 1
    mixed = ExerciseResult("ex9", "failing", [
        TestResult("a", 0, 1, "failed", "one: not run: boom\ntwo: wrong value")])
    assert reason_once(mixed) is mixed                       # real failures stay as they are


@pytest.mark.child
def test_an_empty_k_selection_names_the_ids(course, private_state):
    done = subprocess.run([sys.executable, "-m", "pytest", "-k", "ex03", "-p",
                           "no:cacheprovider"], cwd=course, env=env_for(course, private_state),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 5, done.stdout + done.stderr
    assert "No exercise matches -k 'ex03': the exercise ids are ex1, ex2, ex3, ex4" \
        in done.stdout
    assert "Did you mean:  pytest -k ex3" in done.stdout


@pytest.mark.child
def test_a_closed_pipe_ends_quietly(course, private_state):
    """The reader goes away before anything is written (`... | head` that has finished)."""
    for argv in (["predict", "ex1"], ["status"], ["hint", "ex4"]):
        proc = subprocess.Popen([sys.executable, "-m", "graders", *argv], cwd=course,
                                env=env_for(course, private_state), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        proc.stdout.close()
        err = proc.stderr.read().decode()
        code = proc.wait(timeout=300)
        assert code == 141 and err == "", (argv, code, err)


@pytest.mark.child
def test_a_pytest_run_ends_with_its_status_its_whole_report_and_nothing_left(
        course, private_state, tmp_path):
    """`pytest -k EX` ends without Python's teardown once its hooks have run
    (graders/pytest_plugin.py, _end_now): the exit status, the last line of the report, the
    evaluator's temporary folder and cgroups, and the predict definition's child (ex1) are
    what a normal exit would have given."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**env_for(course, private_state), "TMPDIR": str(tmp)}
    predicted = subprocess.run([sys.executable, "-m", "graders", "predict", "ex1", "B"],
                               cwd=course, env=env, capture_output=True, text=True, timeout=300)
    assert predicted.returncode == 0, predicted.stdout + predicted.stderr

    def run(exercise: str) -> tuple[int, str]:
        proc = subprocess.Popen([sys.executable, "-m", "pytest", "-k", exercise], cwd=course,
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        out, _ = proc.communicate(timeout=600)
        made = [p for p in Path("/sys/fs/cgroup").glob(f"*/z2r-{proc.pid}-*")] + \
            [p for p in Path("/sys/fs/cgroup").glob(f"z2r-{proc.pid}-*")]
        assert made == [], made
        assert list(tmp.iterdir()) == [], list(tmp.iterdir())
        return proc.returncode, out.rstrip().splitlines()[-1]

    code, last = run("ex3")
    assert code == 1 and re.search(r"=+ 1 failed, 3 deselected in [\d.]+s =+$", last), last
    fix_ex3(course)
    code, last = run("ex3")
    assert code == 0 and re.search(r"=+ 1 passed, 3 deselected in [\d.]+s =+$", last), last
    code, last = run("ex1")   # the prediction stands; its run is not there: not complete
    assert code == 1 and "1 failed" in last, last
