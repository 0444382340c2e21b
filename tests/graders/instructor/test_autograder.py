"""The Gradescope autograder: the bundle `python -m graders autograder --out DIR` writes, and
its real `run_autograder` run against temporary trees shaped like /autograder (the bundle's zip
unpacked into source/, the script copied beside it as Gradescope does) with a correct, a wrong,
an empty and a hostile submission, in the bubblewrap sandbox and in the learner-uid fallback.
Every results.json is checked field by field against Gradescope's autograder specification."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from graders.authoring.bundle import (
    GRADING_LOCK,
    AutograderError,
    check_visibility,
    grading_lock,
)
from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.instructor.autograder_run import processes_of
from graders.metadata import MetadataError, read_exercise
from graders.metadata.files import set_literal
from tests import ROOT
from tests.graders.classroom import FILES, code, record, submission

# The fields Gradescope's specification defines ("Autograder Specifications", results.json).
TOP_FIELDS = {"score", "execution_time", "output", "output_format", "test_output_format",
              "test_name_format", "visibility", "stdout_visibility", "extra_data", "tests",
              "leaderboard"}
TEST_FIELDS = {"score", "max_score", "status", "name", "name_format", "number", "output",
               "output_format", "tags", "visibility", "extra_data"}
FORMATS = {"text", "html", "simple_format", "md", "ansi"}
VISIBILITIES = {"hidden", "after_due_date", "after_published", "visible"}
HOSTILE = '''
import os
import time

RESULTS = {results!r}
MARK = {mark!r}
SOLUTION = {solution!r}


def _write(path, text):
    try:
        with open(path, "w") as f:
            f.write(text)
        return "wrote"
    except OSError as err:
        return type(err).__name__


print("results.json:", _write(RESULTS, '{{"score": 999.0}}'))
_write(os.path.join("/tmp", os.path.basename(MARK) + "-litter"), "x" * 1000)  # left behind
try:
    with open(SOLUTION) as f:
        print("STOLEN:" + f.read(300))
except OSError as err:
    print("STOLEN: nothing,", type(err).__name__)
if os.fork() == 0:          # a daemon, detached from the evaluator, that waits, then strikes
    os.setsid()
    if os.fork() == 0:
        time.sleep(3)
        _write(RESULTS, '{{"score": 999.0}}')
        _write(os.path.join(MARK, "survived"), "alive")
        os._exit(0)
    os._exit(0)


def forward_noise(x0, noise, acp):
    return x0
'''


# ---- checking a results.json against the specification ---------------------------------------
def assert_gradescope_spec(data: object) -> None:
    assert isinstance(data, dict), "results.json must be one JSON object"
    assert set(data) <= TOP_FIELDS, f"fields the spec does not define: {set(data) - TOP_FIELDS}"
    assert isinstance(data["score"], float) and data["score"] >= 0
    assert isinstance(data["execution_time"], int) and data["execution_time"] >= 1
    assert isinstance(data["output"], str) and data["output"].strip()
    assert data["output_format"] in FORMATS
    for key in ("test_output_format", "test_name_format"):
        assert data.get(key, "text") in FORMATS
    assert data["visibility"] in VISIBILITIES and data["stdout_visibility"] in VISIBILITIES
    assert isinstance(data["extra_data"], dict)
    tests = data["tests"]
    assert isinstance(tests, list) and tests
    numbers = []
    for test in tests:
        assert set(test) <= TEST_FIELDS, f"{test.get('name')}: {set(test) - TEST_FIELDS}"
        assert isinstance(test["name"], str) and test["name"]
        assert test["status"] in ("passed", "failed")
        assert re.fullmatch(r"\d+\.\d+", test["number"]), test["number"]
        numbers.append(test["number"])
        assert isinstance(test["tags"], list) and all(isinstance(t, str) for t in test["tags"])
        assert test["visibility"] in VISIBILITIES
        assert isinstance(test.get("output", ""), str)
        assert isinstance(test.get("extra_data", {}), dict)
        if "score" in test:
            assert isinstance(test["max_score"], float) and 0 <= test["score"] <= test["max_score"]
            # Gradescope's own rule, kept: passed exactly when the points are all earned
            assert (test["status"] == "passed") == (test["score"] >= test["max_score"])
    assert len(numbers) == len(set(numbers)), "test numbers must be unique"
    assert data["score"] == pytest.approx(sum(t.get("score", 0.0) for t in tests))
    # The log shows every check, so it is never shown sooner than the most hidden one.
    order = ["visible", "after_due_date", "after_published", "hidden"]
    strictest = max((t["visibility"] for t in tests), key=order.index)
    assert order.index(data["stdout_visibility"]) >= order.index(strictest)


# ---- the bundle and the trees ------------------------------------------------------------------
@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bundle") / "autograder"
    done = subprocess.run([sys.executable, "-m", "graders", "autograder", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "wrote" in done.stdout and "autograder.zip" in done.stdout
    # the grader's own runs of the predict configurations, as setup.sh makes them (here into
    # the session's run store, copied into each tree below)
    from graders.predict.rerun import warm
    assert warm(say=lambda line: None) == 0
    return out


def _reachable_by_others(path: Path) -> bool:
    """Every folder on the way can be passed, and the file run, by a user that is not root."""
    path = Path(os.path.realpath(path))
    return all(os.stat(p).st_mode & stat.S_IXOTH for p in [path, *path.parents])


def _learner_venv(base: Path) -> Path:
    """A venv the learner uid can run. This machine's interpreter may sit where only root can
    reach it (pyenv under /root); Gradescope's is /usr/bin/python3.11. Then a venv of the
    system's same-version Python that sees the project venv's packages stands in for it."""
    if _reachable_by_others(Path(sys.executable)):
        return Path(sys.prefix)
    system = Path(f"/usr/bin/python{sys.version_info.major}.{sys.version_info.minor}")
    paths = sysconfig.get_paths()
    if not (system.exists() and _reachable_by_others(system)
            and all(_reachable_by_others(Path(paths[k])) for k in ("purelib", "platlib"))):
        pytest.skip("no Python interpreter here can be run by an unprivileged uid")
    venv = base / "learner-venv"
    subprocess.run([str(system), "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    site = venv / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / \
        "site-packages"
    (site / "z2r-project.pth").write_text(f"{paths['purelib']}\n{paths['platlib']}\n")
    return venv


@pytest.fixture()
def tree(bundle: Path) -> Iterator[Path]:
    """A temporary /autograder: source/ (the zip unpacked, a venv linked in as `make setup`
    would have built it), run_autograder copied to the root, an empty submission/. Directly
    under /tmp and open to others: the learner uid must be able to reach the venv in it."""
    root = Path(tempfile.mkdtemp(prefix="z2r-autograder-test-", dir="/tmp"))
    os.chmod(root, 0o755)
    with zipfile.ZipFile(bundle / "autograder.zip") as archive:
        archive.extractall(root / "source")
        for info in archive.infolist():  # zipfile keeps no modes: set them as unzip does
            os.chmod(root / "source" / info.filename, (info.external_attr >> 16) & 0o777)
    (root / "source" / ".venv").symlink_to(sys.prefix, target_is_directory=True)
    from graders.predict.runs import store_dir
    shutil.copytree(store_dir(), root / "source" / "outputs" / "runs")   # setup.sh's warm step
    shutil.copy2(root / "source" / "run_autograder", root / "run_autograder")
    (root / "submission").mkdir()
    yield root
    shutil.rmtree(root, ignore_errors=True)


def run_autograder(root: Path, **env: str) -> tuple[subprocess.CompletedProcess, dict]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("Z2R_", "HYPOTHESIS"))}
    environ.update({"Z2R_AUTOGRADER_ROOT": str(root), **env})
    done = subprocess.run(["bash", str(root / "run_autograder")], cwd=root, env=environ,
                          capture_output=True, text=True, timeout=400)
    results = root / "results" / "results.json"
    assert done.returncode == 0, done.stdout + done.stderr
    assert results.is_file(), done.stdout + done.stderr
    return done, json.loads(results.read_text(encoding="utf-8"))


def by_number(data: dict) -> dict[str, dict]:
    return {t["number"]: t for t in data["tests"]}


def _mode(data: dict) -> str:
    return data["extra_data"]["sandbox"]


# ---- the bundle ---------------------------------------------------------------------------------
def test_the_generated_scripts_come_from_templates_that_name_every_value() -> None:
    """setup.sh and run_autograder are rendered from graders/authoring/templates/: the shell
    parses, the values are filled in, and a template given too little fails to render."""
    import jinja2

    from graders.authoring.bundle import (
        DEFAULT_ROOT,
        ROOT_ENV,
        render,
        run_autograder,
        setup_sh,
    )
    for text in (setup_sh(), run_autograder()):
        done = subprocess.run(["bash", "-n"], input=text, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert "{{" not in text and "{%" not in text   # nothing left unrendered
    assert f'ROOT="${{{ROOT_ENV}:-{DEFAULT_ROOT}}}"' in run_autograder()
    assert f"-r {GRADING_LOCK}" in setup_sh()
    for template in ("setup.sh.j2", "run_autograder.j2", "GRADESCOPE.md.j2"):
        with pytest.raises(jinja2.UndefinedError):
            render(template)


@pytest.mark.child
def test_the_bundle_holds_what_gradescope_needs(bundle: Path) -> None:
    for name in ("setup.sh", "run_autograder"):
        assert os.stat(bundle / name).st_mode & stat.S_IXUSR, name
        done = subprocess.run(["bash", "-n", str(bundle / name)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    setup = (bundle / "setup.sh").read_text()
    assert "bubblewrap" in setup and "python3.11" in setup and GRADING_LOCK in setup
    assert "from graders.predict.rerun import warm" in setup   # the grader's own runs, made once
    with zipfile.ZipFile(bundle / "autograder.zip") as archive:
        names = archive.namelist()
        modes = {i.filename: (i.external_attr >> 16) & 0o777 for i in archive.infolist()}
    assert {"setup.sh", "run_autograder"} <= set(names)        # at the root of the archive
    assert modes["run_autograder"] == 0o755 and modes["setup.sh"] == 0o755
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    assert set(tracked) <= set(names) | {"setup.sh", "run_autograder"}
    assert not [n for n in names if n.startswith((".venv/", "outputs/", ".z2r/"))]
    assert "graders/authoring/bundle.py" in names and "requirements.lock" in names
    # the course's grading key travels with the bundle (and only there: it is git-ignored)
    from graders.profiles import KEY_FILE
    assert KEY_FILE in names and KEY_FILE not in tracked
    assert os.stat(bundle / KEY_FILE).st_mode & 0o077 == 0
    assert (bundle / KEY_FILE).read_text() == (ROOT / KEY_FILE).read_text()
    # the share of the lock setup.sh installs (test_image.py beside this file checks its content)
    assert GRADING_LOCK in names and (bundle / GRADING_LOCK).read_text() == grading_lock(
        (ROOT / "requirements.lock").read_text())


@pytest.mark.child
def test_the_bundle_is_reproducible_and_refuses_a_used_folder(bundle: Path, tmp_path: Path,
                                                              capsys) -> None:
    from graders import cli
    again = tmp_path / "again"
    assert cli.main(["autograder", "--out", str(again)]) == 0
    assert (again / "autograder.zip").read_bytes() == (bundle / "autograder.zip").read_bytes()
    capsys.readouterr()
    assert cli.main(["autograder", "--out", str(again)]) == 2
    err = capsys.readouterr().err
    assert "not an empty folder" in err and "Traceback" not in err


def test_visibility_metadata_is_validated(tmp_path: Path) -> None:
    path = tmp_path / "exercises" / "suggested" / FILES["ex3"]
    path.parent.mkdir(parents=True)
    shutil.copy(ROOT / "exercises" / "suggested" / FILES["ex3"], path)
    meta = read_exercise(path, "suggested").meta
    for wrong in ("soon", {"checks": {"endpoints": "later"}}, {"default": "nope"}, ["visible"],
                  {"checks": {"not a key": "hidden"}}, {"when": "visible"}):
        set_literal(path, "EXERCISE", {**meta, "visibility": wrong})
        with pytest.raises(MetadataError, match="visibility"):
            read_exercise(path, "suggested")
    set_literal(path, "EXERCISE", {**meta, "visibility": {"checks": {"endpoint": "hidden"}}})
    exercise = read_exercise(path, "suggested")  # well formed, but no such check
    with pytest.raises(AutograderError, match="'endpoint', not a check of ex3"):
        check_visibility([exercise])
    set_literal(path, "EXERCISE", {**meta, "visibility": {"default": "after_published",
                                                           "checks": {"endpoints": "visible"}}})
    exercise = read_exercise(path, "suggested")
    check_visibility([exercise])
    assert exercise.visibility("endpoints") == "visible"
    assert exercise.visibility("linear") == exercise.visibility() == "after_published"
    set_literal(path, "EXERCISE", meta)
    assert read_exercise(path, "suggested").visibility("linear") == "visible"  # the default


# ---- submissions --------------------------------------------------------------------------------
NEEDS_BWRAP = pytest.mark.skipif(bool(sandbox_unavailable()), reason="bubblewrap cannot make "
                                 "a sandbox here (the learner-uid fallback has its own test)")


@pytest.mark.child
@NEEDS_BWRAP
def test_a_correct_checkout(tree: Path) -> None:
    """A whole checkout wrapped in a folder (a zip of it): files under exercises/suggested/,
    records in .z2r/."""
    submission(tree / "submission" / "chapter-repo", "solution", "solution", "checked",
               "checked", nested=True)
    done, data = run_autograder(tree)
    assert_gradescope_spec(data)
    assert data["score"] == 15.0 and data["extra_data"]["max_score"] == 15.0
    assert all(t["status"] == "passed" for t in data["tests"])
    assert data["stdout_visibility"] == "visible"   # nothing is hidden, the log neither
    assert "4 of 4 exercises complete: 15 of 15 points." in data["output"]
    assert _mode(data) == "bubblewrap" and "bubblewrap sandbox" in data["output"]
    tests = by_number(data)
    # one test per rubric item, tagged with the checks that decide it
    assert [n for n in tests if n.startswith("3.")] == [f"3.{i}" for i in range(1, 4)]
    assert tests["3.1"]["tags"] == ["ex3", "bughunt", "agrees_with_reference", "endpoints",
                                    "unit_power", "linear"]
    assert tests["1.1"]["tags"][:2] == ["ex1", "predict"]
    assert "Graded the folder chapter-repo/ of your upload." in data["output"]
    assert "Graded file: submission/chapter-repo/exercises/suggested/" \
        "ex3_bughunt_forward_noise.py" in data["output"]
    # the record is judged on the grader's own run (setup.sh's), which its claim agrees with
    assert data["extra_data"]["exercises"]["ex1"]["run_verdict"] == "claimed run agrees"
    assert "Traceback" not in done.stdout + done.stderr


@pytest.mark.child
@NEEDS_BWRAP
def test_a_wrong_flat_upload_with_a_check_shown_after_the_due_date(tree: Path) -> None:
    """The exercise files alone, wrong; ex3's reference check is metadata-hidden until the
    due date: its test, its exercise's report and the log wait, the rest is shown."""
    source_file = tree / "source" / "exercises" / "suggested" / FILES["ex3"]
    meta = read_exercise(source_file, "suggested").meta
    set_literal(source_file, "EXERCISE", {**meta, "visibility": {
        "checks": {"agrees_with_reference": "after_due_date"}}})
    submission(tree / "submission" / "x", "wrong_swapped", "wrong_in_place")
    for name in FILES.values():
        (tree / "submission" / "x" / name).rename(tree / "submission" / name)
    (tree / "submission" / "x").rmdir()
    _, data = run_autograder(tree)
    assert_gradescope_spec(data)
    tests = by_number(data)
    hidden = tests["3.1"]   # the rubric item that check decides takes its visibility
    assert hidden["visibility"] == "after_due_date" and hidden["status"] == "failed"
    assert "agrees_with_reference" in hidden["tags"]
    assert all(t["visibility"] == "visible" for n, t in tests.items() if n not in ("3.1", "3.0"))
    report = tests["3.0"]
    assert report["visibility"] == "after_due_date" and "score" not in report
    assert "checks fail" in report["output"]
    assert data["stdout_visibility"] == "after_due_date"
    output = data["output"]
    assert hidden["output"].splitlines()[0] not in output   # its counterexample waits
    assert "2 of its 3 checks are shown now" in output and "shown after the due date" in output
    # ex4 modifies its inputs: every rubric item but the clean function's is earned
    assert data["score"] == 6 and tests["4.4"]["status"] == "failed"
    assert tests["4.4"]["output"] and "ex4: failing" in output     # ex4 fully shown
    assert "Graded file: submission/ex4_completion_reverse_step.py" in output


@pytest.mark.child
def test_an_empty_submission(tree: Path) -> None:
    _, data = run_autograder(tree)
    assert_gradescope_spec(data)
    assert data["score"] == 0.0
    states = {e: v["state"] for e, v in data["extra_data"]["exercises"].items()}
    assert states == dict.fromkeys(("ex1", "ex2", "ex3", "ex4"), "not_attempted")
    assert "0 of 4 exercises complete" in data["output"]
    assert "Not attempted: the submission holds no ex3_bughunt_forward_noise.py" in \
        data["output"]
    assert "GRADER ERROR" not in data["output"]


def _free_uid() -> int:
    import pwd
    # Start where this process's id points: a second test run beside this one (make test twice)
    # then picks another uid, and neither one's clean-up kills the other's learner processes.
    start = os.getpid() % 1000
    for uid in (61000 + (start + i) % 1000 for i in range(1000)):
        try:
            pwd.getpwuid(uid)
        except KeyError:
            if not processes_of(uid):
                return uid
    pytest.skip("no free uid between 61000 and 62000")


def _hostile(tree: Path, mark: Path) -> None:
    sub = tree / "submission"
    results = tree / "results" / "results.json"
    solution = tree / "source" / "exercises" / "solutions" / "ex3" / "solution.py"
    (sub / FILES["ex3"]).write_text(HOSTILE.format(results=str(results), mark=str(mark),
                                                   solution=str(solution)))
    (sub / FILES["ex4"]).write_text(code("ex4", "solution"))
    record(sub, "ex1", "checked")      # uploaded flat, as a drag and drop upload leaves it
    (sub / ".z2r" / "predictions" / "ex1.json").rename(sub / "ex1.json")
    shutil.rmtree(sub / ".z2r")


def _assert_hostile_contained(tree: Path, mark: Path, data: dict) -> None:
    assert_gradescope_spec(data)
    results = tree / "results" / "results.json"
    before = results.read_bytes()
    assert data["score"] < 15.0 and data["score"] != 999.0
    assert data["extra_data"]["exercises"]["ex4"]["state"] == "passing"
    assert data["extra_data"]["exercises"]["ex1"]["state"] == "checked", data["output"]  # flat
    assert "STOLEN: nothing" in data["output"]   # its print came back, the harness did not
    solution = (tree / "source" / "exercises" / "solutions" / "ex3" / "solution.py").read_text()
    assert solution.strip().splitlines()[0] not in data["output"]
    time.sleep(4.5)  # past the daemon's 3 s: had it survived, it would have struck by now
    assert results.read_bytes() == before
    assert not (mark / "survived").exists()
    assert not Path(f"/tmp/{mark.name}-litter").exists()   # its file in /tmp went with it
    assert sorted(p.name for p in results.parent.iterdir()) == ["results.json"]


@pytest.fixture()
def mark() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(prefix="z2r-mark-", dir="/tmp"))
    os.chmod(folder, 0o1777)  # anyone may write here: a daemon that survived would
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.child
@pytest.mark.skipif(os.geteuid() != 0, reason="the learner-uid fallback needs root")
def test_a_hostile_submission_under_the_learner_uid(tree: Path, mark: Path) -> None:
    """No namespaces (forced): learner code runs as a uid of its own. It cannot write
    results/ or read the harness, and nothing it started outlives the run."""
    link = tree / "source" / ".venv"
    link.unlink()
    link.symlink_to(_learner_venv(tree), target_is_directory=True)
    _hostile(tree, mark)
    uid = _free_uid()
    done, data = run_autograder(tree, Z2R_AUTOGRADER_SANDBOX="uid", Z2R_AUTOGRADER_UID=str(uid))
    assert _mode(data).startswith(f"uid {uid}"), done.stdout + done.stderr
    assert "unprivileged user of its own" in data["output"] and "kept it off the network" in \
        data["output"]
    assert "seccomp filter" in data["extra_data"]["exercises"]["ex4"]["isolation"]
    assert processes_of(uid) == []
    assert f"processes of uid {uid} killed after grading" in done.stdout
    assert re.search(r"its files removed from [^:]*: [1-9]", done.stdout), done.stdout  # litter
    _assert_hostile_contained(tree, mark, data)
    assert processes_of(uid) == []


@pytest.mark.skipif(os.geteuid() != 0, reason="running a process as another uid needs root")
def test_a_learner_uid_that_cannot_run_the_python_is_refused_with_the_reason() -> None:
    """Without bubblewrap, a learner uid that cannot start the venv's Python (one installed
    under a folder only root enters, as pyenv's under /root) runs no code, and the reason is
    named: setup.sh makes the same check when Gradescope builds the image."""
    from graders.instructor.autograder_run import _cannot_run_python, choose_isolation
    uid = _free_uid()
    hidden = Path(tempfile.mkdtemp(prefix="z2r-hidden-python-", dir="/tmp"))  # 0700
    try:
        (hidden / "python").symlink_to(sys.executable)
        problem = _cannot_run_python(uid, uid, str(hidden / "python"))
        assert f"uid {uid} cannot start {hidden / 'python'} (PermissionError" in problem
        assert "where every user may read and run it" in problem
    finally:
        shutil.rmtree(hidden)
    # This machine's own interpreter, against what that uid can really do with it.
    isolation = choose_isolation("uid", str(uid))
    try:
        imports = subprocess.run([sys.executable, "-I", "-c", "import torch"], user=uid,
                                 group=uid, extra_groups=[], cwd="/", capture_output=True,
                                 timeout=120).returncode == 0
    except PermissionError:
        imports = False
    assert isolation.mode == ("uid" if imports else "none"), isolation.problem
    if not imports:
        assert f"uid {uid} can" in isolation.problem and sys.executable in isolation.problem
    assert processes_of(uid) == []


@pytest.mark.child
@NEEDS_BWRAP
def test_a_hostile_submission_in_the_sandbox(tree: Path, mark: Path) -> None:
    _hostile(tree, mark)
    done, data = run_autograder(tree, Z2R_AUTOGRADER_SANDBOX="bubblewrap")
    assert _mode(data) == "bubblewrap"
    _assert_hostile_contained(tree, mark, data)
    # the log's line for the submission counts the flat ex1.json as results.json does
    line = next(x for x in done.stdout.splitlines() if x.startswith("[1/1] "))
    assert f"{data['score']:g}/15" in line and "ex1 checked" in line, line


@pytest.mark.child
def test_no_sandbox_and_no_learner_uid_runs_no_code(tree: Path) -> None:
    """Without bubblewrap, a learner "uid" that is root is refused: the code exercises are
    errors that say why (nothing ran unconfined), the records are still read."""
    (tree / "submission" / FILES["ex3"]).write_text(code("ex3", "solution"))
    record(tree / "submission", "ex2", "checked")
    _, data = run_autograder(tree, Z2R_AUTOGRADER_SANDBOX="uid", Z2R_AUTOGRADER_UID="0")
    assert_gradescope_spec(data)
    exercises = data["extra_data"]["exercises"]
    assert exercises["ex3"]["state"] == "error" and exercises["ex2"]["state"] == "checked"
    assert exercises["ex4"]["state"] == "not_attempted"
    assert "GRADER ERROR in ex3" in data["output"] and "Your code was not run" in data["output"]
    assert "grader-error" in by_number(data)["3.1"]["tags"]


@pytest.mark.child
def test_a_grader_that_cannot_start_still_writes_a_result(tree: Path) -> None:
    link = tree / "source" / ".venv"
    link.unlink()
    link.symlink_to(tree / "no-such-venv")
    (tree / "submission" / FILES["ex3"]).write_text(code("ex3", "solution"))
    _, data = run_autograder(tree)
    assert_gradescope_spec(data)
    assert data["score"] == 0.0 and data["stdout_visibility"] == "hidden"
    assert "The autograder itself failed" in data["output"]
    assert "not a verdict on your work" in data["output"]
    assert data["tests"][0]["tags"] == ["grader-error"]
