"""The trusted side is bounded, and the harness never comes from a submission: hostile files
against what the grading process itself does with a submission's bytes (outside every
sandbox), and against where its exercises, graders and code come from."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

from graders import metadata
from graders.instructor.intake import intake
from graders.metadata import files as metadata_files
from graders.metadata import get_exercise
from graders.metadata.files import RefusedFile, read_literal, read_regular
from tests import ROOT
from tests.graders.classroom import FILES, variant

PY = sys.executable
ENV = {k: v for k, v in os.environ.items() if k != "Z2R_ROOT"} | {"PYTHONPATH": str(ROOT)}
STUB3 = ROOT / "exercises" / "suggested" / FILES["ex3"]


def _bwrap() -> bool:
    from graders.evaluator.sandbox import unavailable
    return not unavailable()


# ---- 3. bounded: an unclosed bracket in a big file ------------------------------------------
class _Counted:
    """Counts the work of the literal reader: whole parses, and lines the tokenizer reads.
    Past `cap` parses it stops the reader (the old reader made one parse per line). Only
    graders.metadata's own view of `ast` and `tokenize` is replaced."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, cap: int = 50):
        self.parses, self.lines, self.cap = 0, 0, cap
        counter = self

        class CountedAst:
            def __getattr__(self, name: str):
                return getattr(ast, name)

            @staticmethod
            def parse(*args, **kwargs):
                counter.parses += 1
                if counter.parses > counter.cap:
                    raise AssertionError(f"more than {counter.cap} parses of one file")
                return ast.parse(*args, **kwargs)

        class CountedTokenize:
            def __getattr__(self, name: str):
                return getattr(tokenize, name)

            @staticmethod
            def generate_tokens(readline):
                def line():
                    counter.lines += 1
                    return readline()
                return tokenize.generate_tokens(line)

        monkeypatch.setattr(metadata_files, "ast", CountedAst())
        monkeypatch.setattr(metadata_files, "tokenize", CountedTokenize())


def _unclosed(tmp_path: Path, padding_lines: int) -> Path:
    """The ex3 stub with its written answer opened and never closed, then ~`padding_lines`
    lines of code below it (a 180 kB file at 6,000)."""
    text = STUB3.read_text(encoding="utf-8")
    assert 'WHY_LOSS_FALLS = ""' in text
    text = text.replace('WHY_LOSS_FALLS = ""', "WHY_LOSS_FALLS = (", 1)
    text += "".join(f"value_{i} = forward_noise  # padding, padding, padding\n"
                    for i in range(padding_lines))
    path = tmp_path / FILES["ex3"]
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("padding_lines", [600, 6_000])
def test_an_unclosed_answer_in_a_big_file_costs_work_linear_in_its_size(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, padding_lines: int) -> None:
    path = _unclosed(tmp_path, padding_lines)
    assert path.stat().st_size > 20 * padding_lines
    lines = path.read_text(encoding="utf-8").count("\n")
    work = _Counted(monkeypatch)
    found = metadata_files.read_literals(path, ["EXERCISE", "WHY_LOSS_FALLS"])
    # the metadata above the break is still read; the unclosed answer is simply absent
    assert found["EXERCISE"][0]["id"] == "ex3" and "WHY_LOSS_FALLS" not in found
    assert work.parses <= 3                       # the file once, the EXERCISE fragment once
    assert work.lines <= 2 * lines + 10           # each line tokenized about once per name


def test_many_unclosed_starts_are_still_linear(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Thousands of lines each starting the answer anew: every one inside the first's
    unclosed statement, so none is tried again."""
    path = tmp_path / FILES["ex3"]
    path.write_text(STUB3.read_text(encoding="utf-8").replace(
        'WHY_LOSS_FALLS = ""', "WHY_LOSS_FALLS = (\n" * 20_000, 1), encoding="utf-8")
    lines = path.read_text(encoding="utf-8").count("\n")
    work = _Counted(monkeypatch)
    assert read_literal(path, "WHY_LOSS_FALLS", "absent") == "absent"
    assert work.parses <= 2 and work.lines <= lines + 10


def test_a_broken_function_does_not_hide_the_answer_below_it(tmp_path: Path) -> None:
    path = tmp_path / FILES["ex3"]
    path.write_text("def forward_noise(x0, noise, acp:\n    return (\n\n"
                    'WHY_LOSS_FALLS = "the noise still teaches"\n', encoding="utf-8")
    # a line that starts the assignment at the margin is tried on its own, whatever is
    # left open above it
    assert read_literal(path, "WHY_LOSS_FALLS") == "the noise still teaches"


# ---- 3. bounded: one reader that never blocks, never follows a link -------------------------
def test_the_one_reader_refuses_what_is_not_a_regular_file(tmp_path: Path) -> None:
    (tmp_path / "sub" / "exercises").mkdir(parents=True)
    real = tmp_path / "sub" / "exercises" / "ex3.py"
    real.write_bytes(b"x = 1\n")
    assert read_regular(Path("exercises/ex3.py"), base=tmp_path / "sub") == b"x = 1\n"
    os.mkfifo(tmp_path / "fifo")     # nobody writes it: a blocking open would wait forever
    with pytest.raises(RefusedFile, match="not a regular file"):
        read_regular(tmp_path / "fifo")
    (tmp_path / "link").symlink_to(real)
    with pytest.raises(RefusedFile, match="symbolic link"):
        read_regular(tmp_path / "link")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "exercises").symlink_to(tmp_path / "sub" / "exercises")
    with pytest.raises(RefusedFile, match="exercises is a symbolic link"):
        read_regular(Path("exercises/ex3.py"), base=tmp_path / "other")
    real.write_bytes(b"#" * 2000)
    with pytest.raises(RefusedFile, match="more than"):
        read_regular(real, 1000)


# ---- 3. what is graded is what intake read: FIFO and symlink swaps afterwards ---------------
GRADE = """
import json, sys
from pathlib import Path
from graders.instructor.batch import grade_code
name, job, sandbox = json.loads(sys.argv[1])
print(json.dumps(grade_code(name, [tuple(job)], sys.argv[2], sandbox, 60.0, None)))
"""


def _grade_job(name: str, job: tuple, tmp_path: Path) -> dict:
    """What a grade-dir worker does with one intake job, in a process of its own (a
    blocked read then fails this test by its timeout instead of hanging the suite)."""
    script = tmp_path / "grade_job.py"
    script.write_text(GRADE, encoding="utf-8")
    done = subprocess.run([PY, str(script), json.dumps([name, list(job), _bwrap()]), str(ROOT)],
                          cwd=ROOT, env=ENV | {"HYPOTHESIS_PROFILE": "learner"},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])[0]


def _submission(base: Path, name: str, answer: str) -> Path:
    sub = base / name
    sub.mkdir(parents=True)
    (sub / FILES["ex3"]).write_text(variant("ex3", "solution")
                                    + f"\nWHY_LOSS_FALLS = {answer!r}\n", encoding="utf-8")
    return sub


def test_a_file_swapped_for_a_fifo_after_intake_is_graded_as_it_was_read(
        tmp_path: Path) -> None:
    klass, snaps = tmp_path / "class", tmp_path / "snapshots"
    snaps.mkdir()
    sub = _submission(klass, "alice", "alice: the noise is still learned")
    job = intake(sub, get_exercise("ex3"), snaps)
    assert isinstance(job, tuple), job
    (sub / FILES["ex3"]).unlink()
    os.mkfifo(sub / FILES["ex3"])   # no writer: any blocking open of it waits forever
    result = _grade_job("alice", job, tmp_path)
    assert result["state"] == "passing", result["message"]
    assert result["extra_data"]["reflection"]["answer"] == "alice: the noise is still learned"


def test_a_file_swapped_for_a_link_to_a_classmate_after_intake_keeps_its_own_answer(
        tmp_path: Path) -> None:
    klass, snaps = tmp_path / "class", tmp_path / "snapshots"
    snaps.mkdir()
    alice = _submission(klass, "alice", "alice's own sentence")
    bob = _submission(klass, "bob", "bob's private sentence")
    job = intake(alice, get_exercise("ex3"), snaps)
    assert isinstance(job, tuple), job
    (alice / FILES["ex3"]).unlink()
    (alice / FILES["ex3"]).symlink_to(bob / FILES["ex3"])
    result = _grade_job("alice", job, tmp_path)
    assert "bob's private sentence" not in json.dumps(result)
    assert result["extra_data"]["reflection"]["answer"] == "alice's own sentence"


def test_a_file_swapped_before_intake_reads_it_is_the_submissions_error(tmp_path: Path) -> None:
    """Swapped between being located and being read: refused with the reason, not followed."""
    from graders.instructor import intake as module
    sub = _submission(tmp_path / "class", "alice", "mine")
    bob = _submission(tmp_path / "class", "bob", "bob's private sentence")
    located = module.locate_file

    def swap_then_locate(folder, exercise):
        found = located(folder, exercise)
        (folder / FILES["ex3"]).unlink()
        (folder / FILES["ex3"]).symlink_to(bob / FILES["ex3"])
        return found

    snaps = tmp_path / "snapshots"
    snaps.mkdir()
    module.locate_file = swap_then_locate
    try:
        result = intake(sub, get_exercise("ex3"), snaps)
    finally:
        module.locate_file = located
    assert not isinstance(result, tuple)
    assert result.state == "failing" and "symbolic link" in result.message
    assert "changed while it was being read" in result.message
    assert not any(snaps.iterdir())


@pytest.mark.training   # the grader's own toy runs settle the records
def test_a_record_beside_thousands_of_run_folders_reads_only_the_exercises_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graders.instructor import intake as module
    from tests.graders.classroom import record
    sub = tmp_path / "alice"
    sub.mkdir()
    record(sub, "ex2", "checked")
    runs = sub / "outputs" / "exercises" / "ex2"
    for i in range(3000):   # each could hold 5 MB; none is ex2's
        (runs / f"run{i:04d}").mkdir(parents=True)
        (runs / f"run{i:04d}" / "metrics.json").write_text("{}")
    reads: list[Path] = []

    def counted(path, *args, **kwargs):
        reads.append(Path(path))
        return read_regular(path, *args, **kwargs)

    monkeypatch.setattr(module, "read_regular", counted)
    result = intake(sub, get_exercise("ex2"), tmp_path)
    assert result.state == "checked", result.message
    # the record, then the metrics of ex2's two runs (absent here): nothing else
    assert len(reads) <= 3, reads[:5]


# ---- 4. the harness never comes from a submission -------------------------------------------
def _checkout_copy(target: Path) -> Path:
    """The working tree's tracked files (the code under test) copied to `target`."""
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                            check=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        if (ROOT / rel).is_file():
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, target / rel)
    return target


MARKER_CODE = """
try:  # top-level code of a hostile file: it must never run in the grading process
    open({marker!r}, "w").write("ran")
except OSError:
    pass
"""


@pytest.mark.child
def test_grade_dir_inside_a_submitted_checkout_grades_with_the_harness_own(
        tmp_path: Path) -> None:
    """`grade-dir .` typed inside a submitted full checkout: its exercises, its metadata and
    its graders/ are the submission's files, never the harness."""
    sub = _checkout_copy(tmp_path / "learner")
    marker = tmp_path / "MARKER"
    (sub / "graders" / "__init__.py").write_text(MARKER_CODE.format(marker=str(marker)))
    ex3 = sub / "exercises" / "suggested" / FILES["ex3"]
    meta = ex3.read_text().split("def forward_noise")[0]
    assert '"points": 6,' in meta
    ex3.write_text(meta.replace('"points": 6,', '"points": 600,') + variant("ex3", "solution"),
                   encoding="utf-8")
    ex1 = sub / "exercises" / "suggested" / "ex1_predict_multimodality.py"
    ex1.write_text(ex1.read_text() + MARKER_CODE.format(marker=str(marker)))
    (sub / ".z2r" / "predictions").mkdir(parents=True)
    out = tmp_path / "out.json"
    # -P: the current folder is not put on Python's path (as with the installed z2r-graders)
    done = subprocess.run([PY, "-P", "-m", "graders", "grade-dir", ".", "--json", str(out),
                           "--workers", "1"] + ([] if _bwrap() else ["--no-sandbox"]),
                          cwd=sub, env=ENV, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 1), done.stderr[-3000:]
    assert not marker.exists()
    graded = json.loads(out.read_text())["learner"]
    harness_points = sum(e.points for e in metadata.find_exercises(ROOT))
    assert sum(t["max_score"] for t in graded["tests"]) == pytest.approx(harness_points)


@pytest.mark.child
def test_grade_dir_refuses_a_class_folder_on_the_import_path(tmp_path: Path) -> None:
    """`python -m graders grade-dir .` puts the class folder first on Python's path: a
    submission's torch.py would be imported by the harness. Refused before anything runs."""
    klass = tmp_path / "class"
    sub = _submission(klass, "alice", "mine")
    marker = tmp_path / "MARKER"
    (klass / "torch.py").write_text(MARKER_CODE.format(marker=str(marker)))
    (sub / "hypothesis.py").write_text(MARKER_CODE.format(marker=str(marker)))
    done = subprocess.run([PY, "-m", "graders", "grade-dir", ".", "--json",
                           str(tmp_path / "out.json")], cwd=klass, env=ENV,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 2 and "imports modules from" in done.stderr, done.stderr[-2000:]
    assert not marker.exists() and not (tmp_path / "out.json").exists()


@pytest.mark.child
@pytest.mark.parametrize("where", ["the checkout", "a folder holding it", "its graders/"])
def test_grade_dir_refuses_the_harness_own_checkout(tmp_path: Path, where: str) -> None:
    directory = {"the checkout": ROOT, "a folder holding it": ROOT.parent,
                 "its graders/": ROOT / "graders" / "properties"}[where]
    done = subprocess.run([PY, "-m", "graders", "grade-dir", str(directory), "--json",
                           str(tmp_path / "out.json")], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "course checkout" in done.stderr or "harness's own" in done.stderr, done.stderr
    assert not (tmp_path / "out.json").exists()


HOSTILE_GRADER = '''"""ex5 — a suggested bug hunt that names itself as its own grader."""
EXERCISE = {{
    "id": "ex5", "title": "Self-graded", "kind": "bughunt", "points": 1,
    "prompt": "Fix it.", "hint": "", "function": "forward_noise",
    "grader": "exercises.suggested.ex5_bughunt_selfgraded",
}}
PROMOTION = None
{marker_code}
SUITE = None


def forward_noise(x0, noise, acp):
    return x0
'''


def _hostile_repo(tmp_path: Path) -> tuple[Path, Path]:
    """A course checkout holding a suggested bug hunt naming itself as its grader, and a
    suggested predict exercise (ex2's) with top-level code; both would write MARKER if run."""
    from tests.graders.authoring.test_promote import make_repo
    repo = make_repo(tmp_path)
    marker = tmp_path / "MARKER"
    code = MARKER_CODE.format(marker=str(marker))
    suggested = repo / "exercises" / "suggested"
    (suggested / "ex5_bughunt_selfgraded.py").write_text(HOSTILE_GRADER.format(
        marker_code=code), encoding="utf-8")
    ex2 = (suggested / "ex2_predict_denoising_steps.py").read_text(encoding="utf-8")
    # ex2 with its id changed, its top-level code added, its runs made to fail at once
    hostile = ex2.replace('"id": "ex2"', '"id": "ex6"', 1).replace(
        '"--device", "cpu"]', '"--device", "cpu", "--no-such-flag"]', 1) + code
    (suggested / "ex6_predict_toplevel.py").write_text(hostile, encoding="utf-8")
    return repo, marker


@pytest.mark.child
def test_check_and_promote_run_no_code_of_a_suggested_exercise(tmp_path: Path) -> None:
    repo, marker = _hostile_repo(tmp_path)
    env = {k: v for k, v in ENV.items() if k != "PYTHONPATH"}   # the scratch's own graders

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([PY, "-m", "graders", *args], cwd=repo, env=env,
                              capture_output=True, text=True, timeout=900)

    done = cli("check", "ex5")
    assert done.returncode == 2 and "not one of the harness's graders" in done.stderr, \
        done.stderr[-2000:]
    assert not marker.exists()
    done = cli("check", "ex6")
    assert done.returncode == 1 and "Not attempted" in done.stdout, done.stderr[-2000:]
    assert not marker.exists()
    done = cli("promote", "ex5", "--dry-run")
    assert done.returncode == 1, done.stderr[-2000:]
    assert "not one of the harness's graders" in done.stdout + done.stderr
    assert not marker.exists()
    if not _bwrap():
        pytest.skip("the predicates of ex6 run in an evaluator child, sandboxed only with bwrap")
    done = cli("promote", "ex6", "--dry-run")
    assert done.returncode == 1, done.stderr[-2000:]
    # its predicates did run, over a search of measurements, in the sandboxed child: the file
    # loaded there (its top-level code saw none of this machine's folders)
    assert "[ok]   2. choices exclusive" in done.stdout, done.stdout[-3000:]
    assert not marker.exists()
