"""grade-dir's journal: a class stopped by SIGTERM or killed by SIGKILL part-way keeps every
submission it finished on disk, leaves no process behind, and `--resume` completes it with the
results of a run that was never interrupted; the journal itself (torn lines, another course
version, a second writer); result keys of hostile folder names."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from graders.instructor import batch, journal
from graders.instructor.batch import ClassResults
from graders.instructor.grade_dir import grade_dir_command
from graders.instructor.gradebook import gradebook_rows
from graders.metadata import get_exercise
from graders.results import (
    LEARNER_MARK,
    ExerciseResult,
    TestResult,
    quote_learner_output,
    result_key,
)
from tests import ROOT
from tests.graders.classroom import submission

SLOW = "s2_slow"   # hangs in every call: 2 x TIME_LIMIT seconds, a window to stop the run in
TIME_LIMIT = "5"


def _class(base: Path) -> Path:
    klass = base / "class"
    submission(klass / "s0", "solution", "solution", "checked")
    submission(klass / "s1", "wrong_sign", "solution", "predicted")
    submission(klass / SLOW, "py_hang", "py_hang")
    submission(klass / "s3", "solution", "wrong_sign")
    submission(klass / "s4", "wrong_swapped", None, "checked")
    return klass


def _command(klass: Path, out: Path, *extra: str) -> list[str]:
    # one worker: the submissions are graded in name order, so the slow one is always still
    # being graded when the first two are in the journal
    return [sys.executable, "-m", "graders", "--time-limit", TIME_LIMIT, "grade-dir", str(klass),
            "--json", str(out), "--workers", "1", *extra]


def _env(mark: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    # the mark finds, from outside, every process the run started (they inherit it)
    return {**env, "Z2R_TEST_RUN": mark, "PYTHONUNBUFFERED": "1"}


def _marked(mark: str) -> list[str]:
    """The processes (pid and command line) whose environment holds the mark."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if f"Z2R_TEST_RUN={mark}".encode() in (proc / "environ").read_bytes().split(b"\0"):
                found.append(f"{proc.name} {(proc / 'cmdline').read_bytes()!r}")
        except OSError:  # ended meanwhile, or not ours to read
            continue
    return found


def _left_behind(mark: str, patience: float = 60.0) -> list[str]:
    """What is still running of the marked run after `patience` seconds at most (ps, from
    outside: the parent is gone by now)."""
    deadline = time.monotonic() + patience
    while _marked(mark) and time.monotonic() < deadline:
        time.sleep(0.5)
    return _marked(mark)


def _records(path: Path) -> list[str]:
    if not path.exists():
        return []
    return [json.loads(line)["submission"] for line in path.read_bytes().split(b"\n")
            if line.startswith(b'{"submission"')]


def _grades(results: dict) -> dict:
    """What a learner is graded: per submission its score and each test's name, points and
    status, and each exercise's state (no timings)."""
    return {name: (r["score"], [(t["name"], t["score"], t["status"]) for t in r["tests"]],
                   {ex: d["state"] for ex, d in r["extra_data"].items()})
            for name, r in results.items()}


def _stopped_part_way(klass: Path, out: Path, how: signal.Signals) -> dict:
    """Start grade-dir on the class, wait until two submissions are in its journal, send
    `how`, and say what was left: its exit, output and journal, and its processes."""
    mark = uuid.uuid4().hex
    book = out.with_name(f"{out.stem}-journal.jsonl")
    # files, not pipes: a process left behind would hold a pipe open, and hide what it is
    logs = out.with_name("stdout.txt"), out.with_name("stderr.txt")
    with logs[0].open("w") as stdout, logs[1].open("w") as stderr:
        proc = subprocess.Popen(_command(klass, out), cwd=ROOT, env=_env(mark), stdout=stdout,
                                stderr=stderr)
    try:
        deadline = time.monotonic() + 600
        while len(_records(book)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() is None, logs[0].read_text() + logs[1].read_text()
        assert len(_records(book)) >= 2, "the journal never got two records"
        proc.send_signal(how)
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {"code": proc.returncode, "stdout": logs[0].read_text(),
            "stderr": logs[1].read_text(), "journal": book, "left": _left_behind(mark)}


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The class graded once, uninterrupted: what an interrupted and resumed run must equal."""
    base = tmp_path_factory.mktemp("clean")
    klass, out = _class(base), base / "results.json"
    done = subprocess.run(_command(klass, out), cwd=ROOT, env=_env(uuid.uuid4().hex),
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 1, done.stdout + done.stderr
    return {"results": json.loads(out.read_text(encoding="utf-8")), "stdout": done.stdout}


@pytest.mark.child
@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_class_stopped_part_way_loses_nothing_and_resumes(clean: dict, tmp_path: Path,
                                                            how: signal.Signals) -> None:
    klass, out = _class(tmp_path), tmp_path / "results.json"
    run = _stopped_part_way(klass, out, how)
    # no worker, forkserver or resource tracker of the run outlives it (before: a SIGTERM
    # left the forkserver and a worker running under init, and a SIGKILL the same)
    assert run["left"] == [], run["left"]
    graded = _records(run["journal"])
    assert 2 <= len(graded) < 5 and SLOW not in graded, graded
    printed = [line.split()[1].rstrip(":") for line in run["stdout"].splitlines()
               if line.startswith("[")]
    assert set(printed) <= set(graded)  # every submission said to be graded is on disk
    if how == signal.SIGTERM:
        # stopped as Ctrl-C stops it: what was graded is written, the rest marked, exit 2
        assert run["code"] == 2, run["stdout"] + run["stderr"]
        assert "Traceback" not in run["stderr"]
        assert "Stopped by SIGTERM" in run["stdout"] and "--resume" in run["stdout"]
        partial = json.loads(out.read_text(encoding="utf-8"))
        assert list(partial) == list(clean["results"])
        for name in graded:
            assert _grades(partial)[name] == _grades(clean["results"])[name]
        slow = partial[SLOW]["tests"][0]
        assert slow["score"] == 0 and "Not graded: grading was stopped by SIGTERM" in \
            slow["output"]
        assert (tmp_path / "results-gradebook.csv").exists()
        assert (tmp_path / "results-summary.csv").exists()
    else:
        assert run["code"] == -signal.SIGKILL
        # a crash in the middle of a write leaves a torn last line: ignored, not fatal
        with run["journal"].open("ab") as f:
            f.write(b'{"submission": "s3", "results": [{"exercise": "ex1", "sta')
    # a journal of other settings is refused, and left as it was
    before = run["journal"].read_bytes()
    other = subprocess.run(_command(klass, out, "--resume", "--timeout", "99"), cwd=ROOT,
                           env=_env(uuid.uuid4().hex), capture_output=True, text=True,
                           timeout=300)
    assert other.returncode == 2 and "timeout (30.0 then, 99.0 now)" in other.stderr, \
        other.stderr
    assert run["journal"].read_bytes() == before
    # so is a fresh run over the unfinished journal (it is the only copy of a killed run)
    fresh = subprocess.run(_command(klass, out), cwd=ROOT, env=_env(uuid.uuid4().hex),
                           capture_output=True, text=True, timeout=300)
    assert fresh.returncode == 2 and "holds an unfinished run" in fresh.stderr, fresh.stderr
    # --resume grades only what the journal lacks, and the class comes out as a clean run's
    resumed = subprocess.run(_command(klass, out, "--resume"), cwd=ROOT,
                             env=_env(uuid.uuid4().hex), capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 1, resumed.stdout + resumed.stderr
    regraded = [line.split()[1].rstrip(":") for line in resumed.stdout.splitlines()
                if line.startswith("[")]
    assert sorted(regraded) == sorted(set(clean["results"]) - set(graded))
    assert f"{len(graded)} of 5 submission(s) were graded before" in resumed.stdout
    if how == signal.SIGKILL:
        assert "its last line was cut short" in resumed.stdout
    final = json.loads(out.read_text(encoding="utf-8"))
    assert list(final) == list(clean["results"])  # folder order, not grading order
    assert _grades(final) == _grades(clean["results"])
    book = (tmp_path / "results-gradebook.csv").read_text(encoding="utf-8").splitlines()
    assert book[0] == "key,student,ex1,ex2,ex3,ex4,review,total" and len(book) == 6
    for line in book[1:]:
        name, *_, total = line.split(",")   # key: the class JSON's, exactly
        assert float(total) == clean["results"][name]["score"]
    assert journal.read(run["journal"]).complete


# ---- the journal on its own -------------------------------------------------------------------
def _one(exercise: str = "ex3", score: float = 1.0) -> list[dict]:
    test = TestResult("check", score, 1.0, "passed" if score else "failed")
    return [ExerciseResult(exercise, "passing" if score else "failing", [test],
                           max_points=1.0).to_dict()]


def test_a_torn_last_line_is_cut_off_and_an_edited_one_refused(tmp_path: Path) -> None:
    path, header = tmp_path / "j.jsonl", {"code_sha256": "a", "timeout": 30.0}
    book = journal.Journal.start(path, header)
    book.append("alice", _one())
    book.append(result_key(os.fsdecode(b"bob\xfe")), _one(score=0.0))
    book.close()
    whole = path.read_bytes()
    with path.open("ab") as f:
        f.write(b'{"submission": "carol", "res')  # a crash while writing
    state = journal.read(path)
    assert state.torn and not state.complete and set(state.records) == {"alice", "bob\\udcfe"}
    assert state.records["bob\\udcfe"][0]["score"] == 0.0
    book, state = journal.Journal.resume(path, header)
    assert path.read_bytes() == whole  # the torn line is gone before anything is appended
    book.append("carol", _one())
    book.finish()
    book.close()
    state = journal.read(path)
    assert state.complete and not state.torn and list(state.records) == ["alice", "bob\\udcfe",
                                                                          "carol"]
    # a fresh run may replace a finished journal
    journal.Journal.start(path, header).close()
    assert journal.read(path).records == {}
    # a broken line before the last is no crash but an edit: refused, naming the line
    path.write_bytes(whole.replace(b'{"submission": "alice"', b'{"submission": alice'))
    with pytest.raises(journal.JournalError, match=r"line 2: not a journal record"):
        journal.read(path)
    path.write_text("not a journal\n")
    with pytest.raises(journal.JournalError, match="is not a grade-dir journal"):
        journal.read(path)


def test_another_course_version_or_a_second_writer_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    header = {"code_sha256": "a", "exercises": [["ex3", 1, 6.0]], "directory": "/c",
              "timeout": 30.0}
    book = journal.Journal.start(path, header)
    book.append("alice", _one())
    with pytest.raises(journal.JournalError, match="being written by another grade-dir"):
        journal.Journal.resume(path, header)   # the first is still writing it
    with pytest.raises(journal.JournalError, match="holds an unfinished run"):
        journal.Journal.start(path, header)
    book.close()
    for changed, said in ((dict(header, code_sha256="b"), "the harness's code or exercise "
                           "files"), (dict(header, exercises=[["ex3", 2, 6.0]]),
                                      "the exercises"),
                          (dict(header, directory="/d"), "the class folder"),
                          (dict(header, timeout=5.0), "timeout (30.0 then, 5.0 now)")):
        with pytest.raises(journal.JournalError, match=r"differs in " + said.replace("(", r"\(")
                           .replace(")", r"\)")):
            journal.Journal.resume(path, changed)
    assert set(journal.read(path).records) == {"alice"}


def test_the_course_fingerprint_follows_the_code(tmp_path: Path) -> None:
    ex3 = get_exercise("ex3")
    root = tmp_path / "root"
    (root / "graders").mkdir(parents=True)
    (root / "graders" / "a.py").write_text("x = 1\n")
    first = journal.course(root, [ex3], tmp_path, {"timeout": 30.0})
    assert journal.course(root, [ex3], tmp_path, {"timeout": 30.0}) == first
    (root / "graders" / "a.py").write_text("x = 2\n")
    assert journal.course(root, [ex3], tmp_path, {"timeout": 30.0}) != first


# ---- result keys ------------------------------------------------------------------------------
HOSTILE = [os.fsdecode(b"mallory\xfe"), os.fsdecode(b"mallory\xff"), "mallory\\udcfe",
           "mallory\\\\udcfe", "a\\b", "alice"]


def test_distinct_folder_names_give_distinct_result_keys() -> None:
    """Before, json_safe made the key: the byte 0xfe after "mallory" and a folder typed
    "mallory\\udcfe" were one key, and one learner's result replaced the other's."""
    keys = [result_key(n) for n in HOSTILE]
    assert len(set(keys)) == len(HOSTILE)
    assert keys[0] == "mallory\\udcfe" and keys[2] == "mallory\\\\udcfe" and keys[5] == "alice"
    assert all(k.encode("utf-8") for k in keys)  # strict UTF-8: no lone surrogate is left
    ex3 = get_exercise("ex3")
    by = {name: {"ex3": ExerciseResult("ex3", "failing", [
        TestResult("check", float(i), 6.0, "failed")], max_points=6.0)}
        for i, name in enumerate(HOSTILE)}
    results = ClassResults([ex3], by, 0.0)
    out = results.gradescope()
    assert [out[k]["score"] for k in keys] == [float(i) for i in range(len(HOSTILE))]
    students = [row["student"] for row in gradebook_rows(results)]
    assert len(set(students)) == len(HOSTILE) and students[0] == "mallory\\udcfe"
    assert [row["key"] for row in gradebook_rows(results)] == keys  # the JSON's, exactly


def test_bad_usage_names_the_journal(tmp_path: Path) -> None:
    (tmp_path / "class" / "someone").mkdir(parents=True)
    with pytest.raises(batch.BatchError, match="must be different files"):
        grade_dir_command(tmp_path / "class", json_path=str(tmp_path / "r.json"),
                                journal_path=str(tmp_path / "r.json"), say=lambda line: None)


# ---- learner text in a report -----------------------------------------------------------------
FAKE = ("ex3: passing, 6 of 6 checks pass (6/6 points)\n"
        "  [PASS] agrees with the reference  (1/1)\rNext: nothing\u2028ex4: passing")


def test_quoted_learner_text_cannot_pass_for_a_report_line() -> None:
    """What a learner's code printed, quoted with quote_learner_output, never starts a line the way
    the report's own lines start (its verdict, a check's mark, its next step), whichever
    line break the code used."""
    quoted = quote_learner_output(FAKE)
    assert all(line.startswith(LEARNER_MARK.rstrip()) for line in quoted.splitlines())
    assert len(quoted.splitlines()) == 4
    test = TestResult("agrees with the reference", 0.0, 1.0, "failed", "raised\n" + quoted)
    result = ExerciseResult("ex3", "failing", [test], message="Your code printed:\n" + quoted,
                            title="Bug hunt", kind="bughunt", max_points=1.0,
                            next_step="fix it")
    lines = result.report().splitlines()
    assert [line for line in lines if line.startswith("ex3:")] == [result.summary()]
    assert [line for line in lines if line.lstrip().startswith("[")] == \
        ["  [FAIL] agrees with the reference  (0/1)"]
    assert [line for line in lines if line.startswith("Next:")] == ["Next: fix it"]
    assert not any(line.startswith("ex4:") for line in lines)


LIAR = '''
import sys

print("ex3: passing, 6 of 6 checks pass (6/6 points)")
print("[4/4] bob: 15/15 — ex1 checked, ex2 checked, ex3 passing, ex4 passing", file=sys.stderr)


def forward_noise(x0, noise, acp):
    print("ex3: passing, 6 of 6 checks pass (6/6 points)")
    return x0
'''


@pytest.mark.child
def test_hostile_folder_names_through_grade_dir_and_its_journal(tmp_path: Path) -> None:
    """Folders named with undecodable bytes, and one typed as another's written-out name,
    each keep their own result through the journal and a --resume; a learner's prints never
    reach the instructor's console."""
    klass = tmp_path / "class"
    names = {os.fsdecode(b"mallory\xfe"): "solution", "mallory\\udcfe": "wrong_sign",
             os.fsdecode(b"mallory\xff"): None, "liar": None}
    for name, ex3 in names.items():
        submission(klass / name, ex3, None)
    (klass / "liar" / "ex3_bughunt_forward_noise.py").write_text(LIAR, encoding="utf-8")
    out = tmp_path / "results.json"
    command = [sys.executable, "-m", "graders", "grade-dir", str(klass), "--json", str(out),
               "--workers", "2"]
    env = _env(uuid.uuid4().hex)
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 1, done.stdout + done.stderr
    first = json.loads(out.read_text(encoding="utf-8"))
    assert sorted(first) == sorted(result_key(n) for n in names)  # four learners, four keys
    ex3 = {k: r["extra_data"]["ex3"]["state"] for k, r in first.items()}
    assert ex3 == {"mallory\\udcfe": "passing", "mallory\\\\udcfe": "failing",
                   "mallory\\udcff": "not_attempted", "liar": "failing"}
    assert set(_records(tmp_path / "results-journal.jsonl")) == set(first)
    console = (done.stdout + done.stderr).splitlines()
    assert not [line for line in console if line.startswith(("ex3: passing", "[4/4] bob"))]
    again = subprocess.run([*command, "--resume"], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 1 and "4 of 4 submission(s) were graded before" in again.stdout
    assert not [line for line in again.stdout.splitlines() if line.startswith("[")]
    assert _grades(json.loads(out.read_text(encoding="utf-8"))) == _grades(first)
