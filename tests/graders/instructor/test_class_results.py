"""A class's results made ready for an LMS and graded across machines: `grade-dir --roster`
(unknown, missing and duplicate entries named), `--lms canvas` (Canvas's gradebook CSV), the
plain gradebook keyed exactly as the JSON, `--only` (a learner regraded in place), `--shard
K/N` run as the Slurm job array's tasks and the Kubernetes Indexed Job's pods would run it
(local processes here), and `merge` (the same files as one run, or a refusal)."""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from graders import cli
from graders.instructor.gradebook import CLASS_ENTRY, gradebook_rows, learners_of
from graders.instructor.roster import RosterError, check_roster, read_roster
from graders.instructor.shards import ShardError, folder_name, parse_shard, shard_of
from graders.results import result_key
from tests import ROOT
from tests.graders.classroom import LMS_ROSTER, code, lms_class

# grade-dir in a subprocess, and the grader's own toy runs that settle the records
pytestmark = [pytest.mark.child, pytest.mark.training]

CLUSTER = ROOT / "graders" / "instructor" / "cluster"
SBATCH = CLUSTER / "grade-shards.sbatch"
JOB = CLUSTER / "grade-shards-job.yaml"


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    return {**env, "PYTHONPATH": str(ROOT)}


def _grade_dir(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graders", "grade-dir", *args], cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=600)


def _csv(path: Path) -> list[list[str]]:
    return list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"), newline="")))


def _untimed(value):
    """A results JSON without its timings (the one field two gradings may differ in)."""
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k != "grading_seconds"}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


@pytest.fixture(scope="module")
def graded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One run over the whole class, with the roster and the Canvas gradebook."""
    base = tmp_path_factory.mktemp("lms")
    klass = lms_class(base / "class")
    roster = base / "roster.csv"
    roster.write_text(LMS_ROSTER, encoding="utf-8")
    out = base / "one.json"
    done = _grade_dir(str(klass), "--json", str(out), "--roster", str(roster), "--lms",
                      "canvas", "--workers", "2")
    return {"done": done, "base": base, "class": klass, "roster": roster, "json": out,
            "results": json.loads(out.read_text(encoding="utf-8")) if out.exists() else {}}


def _per_exercise(result: dict, exercise: str) -> float:
    return sum(t["score"] for t in result["tests"] if t["name"].startswith(exercise + ":"))


# ---- item 3: the roster, the Canvas gradebook, the plain gradebook's key ----------------------
def test_the_roster_names_every_unknown_missing_and_duplicate_entry(graded: dict) -> None:
    done = graded["done"]
    assert done.returncode == 1, done.stdout + done.stderr   # not every learner is complete
    entry = graded["results"][CLASS_ENTRY]["roster"]
    assert entry["unknown"] == ["dave"]
    assert [(r["folder"], r["sis_id"], r["line"]) for r in entry["missing"]] == \
        [("erin", "1004", 5), ("zed", "1004", 8)]
    assert entry["duplicates"] == [{"column": "folder", "value": "carol", "lines": [6, 7]},
                                   {"column": "sis_id", "value": "1004", "lines": [5, 8]}]
    assert entry["ambiguous"] == ["carol"]
    assert sorted(entry["learners"]) == ["=1+1", "alice", "bob"]
    assert entry["learners"]["alice"]["sis_id"] == "1001"
    # the learners' entries are the class's folders, the class entry is no folder's key
    assert sorted(learners_of(graded["results"])) == ["=1+1", "alice", "bob", "carol", "dave"]
    out = done.stdout
    assert "unknown (a folder the roster does not list; graded, in no LMS file): 'dave'" in out
    assert "line 5 folder 'erin' sis_id '1004'" in out and "line 8 folder 'zed'" in out
    assert "folder 'carol' on lines 6, 7" in out and "sis_id '1004' on lines 5, 8" in out


def test_the_canvas_gradebook_is_canvas_import_format(graded: dict) -> None:
    rows = _csv(graded["base"] / "one-canvas.csv")
    header, points, *learners = rows
    assert header[:5] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]
    assert [h.split(":")[0] for h in header[5:]] == ["ex1", "ex2", "ex3", "ex4"]
    assert points == ["Points Possible", "", "", "", "", "1", "1", "6", "7"]
    by_sis = {row[2]: row for row in learners}
    # one row per roster learner with exactly one folder, in roster order; not dave
    # (unknown), carol (two rows), erin and zed (no folder)
    assert [row[2] for row in learners] == ["1001", "1002", "1003"]
    assert by_sis["1001"][:5] == ["Smith, Alice", "", "1001", "alice@u.edu", "A"]
    assert by_sis["1003"][0] == "'=HYPERLINK(\"http://x\")"   # a display name, defused
    roster = {r["sis_id"]: r["folder"] for r in csv.DictReader(io.StringIO(LMS_ROSTER))}
    for sis, row in by_sis.items():
        result = graded["results"][roster[sis]]
        assert [float(v) for v in row[5:]] == [_per_exercise(result, e)
                                               for e in ("ex1", "ex2", "ex3", "ex4")]
    assert by_sis["1001"][7:] == ["6", "0"] and by_sis["1002"][7:] == ["0", "0"]  # ex3, ex4


def test_the_plain_gradebook_keeps_each_json_key(graded: dict) -> None:
    rows = list(csv.DictReader(io.StringIO((graded["base"] / "one-gradebook.csv")
                                           .read_text(encoding="utf-8"), newline="")))
    assert list(rows[0]) == ["key", "student", "sis_id", "login", "name", "section", "roster",
                             "ex1", "ex2", "ex3", "ex4", "review", "total"]
    assert [r["key"] for r in rows] == list(learners_of(graded["results"]))
    formula = next(r for r in rows if r["key"] == "=1+1")
    assert formula["student"] == "'=1+1" and formula["roster"] == "ok"
    assert {r["key"]: r["roster"] for r in rows}["dave"] == "unknown"
    assert {r["key"]: r["roster"] for r in rows}["carol"] == "duplicate"
    for row in rows:
        assert float(row["total"]) == graded["results"][row["key"]]["score"]


def test_hostile_keys_are_kept_exactly_and_start_no_row(graded: dict, tmp_path: Path) -> None:
    """The key column is the JSON key byte for byte, also for names that are not UTF-8, hold
    a carriage return, a backslash or a terminal control; the student column is defused."""
    from graders.instructor.batch import ClassResults
    from graders.instructor.gradebook import csv_text, gradebook_columns
    from graders.metadata import get_exercise
    from graders.results import ExerciseResult, TestResult
    ex3 = get_exercise("ex3")
    names = ["zz\rbob", "\t=1+1", "\x1b[2Jeve", "a\\b", os.fsdecode(b"mallory\xfe"), "bob"]
    by = {n: {"ex3": ExerciseResult("ex3", "failing", [TestResult("c", 1.0, 6.0, "passed")],
                                    max_points=6)} for n in names}
    results = ClassResults([ex3], by, 0.0)
    path = tmp_path / "book.csv"
    path.write_text(csv_text(gradebook_rows(results), gradebook_columns([ex3])),
                    encoding="utf-8", newline="")
    read = list(csv.DictReader(path.open(encoding="utf-8", newline="")))
    assert [r["key"] for r in read] == [result_key(n) for n in names]
    assert [folder_name(r["key"]) for r in read] == names
    assert [r["student"] for r in read][:3] == ["zz\\x0dbob", "'\t=1+1", "\\x1b[2Jeve"]
    assert all(not r["student"].startswith(("=", "+", "-", "@")) for r in read)
    assert [r["total"] for r in read] == ["1"] * len(names)


@pytest.mark.parametrize("text, message", [
    ("folder,sis,login\na,1,x\n", "unknown column(s) 'sis'"),
    ("folder,sis_id,login,email\na,1,x,e\n", "unknown column(s) 'email'"),
    ("folder,sis_id\na,1\n", "lacks login"),
    ("folder,sis_id,login,login\na,1,x,y\n", "login appear twice"),
    ("", "is empty"),
    ("folder,sis_id,login\na,1\n", "line 2: 2 cells where the header has 3"),
    ("folder,sis_id,login\n,1,x\n", "line 2: its folder is empty"),
    ("folder,sis_id,login\na,,x\n", "line 2: its sis_id is empty"),
])
def test_a_bad_roster_is_refused_before_grading(tmp_path: Path, capsys, text: str,
                                                message: str) -> None:
    klass = lms_class(tmp_path / "class")
    roster = tmp_path / "roster.csv"
    roster.write_text(text, encoding="utf-8")
    out = tmp_path / "out.json"
    assert cli.main(["grade-dir", str(klass), "--roster", str(roster), "--json",
                     str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists() and not (tmp_path / "out-journal.jsonl").exists()


def test_a_roster_read_as_spreadsheets_write_it(tmp_path: Path) -> None:
    """A BOM, a header in other case and order, spaces around cells, blank lines: read."""
    roster = tmp_path / "roster.csv"
    roster.write_bytes("\ufeffSIS_ID, Login ,Folder,Section\n 7 ,x@u, a ,S1\n\n8,y@u,b,\n"
                       .encode("utf-8"))
    read = read_roster(roster)
    assert [(r.folder, r.sis_id, r.login, r.section, r.line) for r in read.rows] == \
        [("a", "7", "x@u", "S1", 2), ("b", "8", "y@u", "", 4)]
    check = check_roster(read, ["a", "c"])
    assert list(check.learners) == ["a"] and check.unknown == ["c"]
    assert [r.folder for r in check.missing] == ["b"]
    roster.write_bytes(b"folder,sis_id,login\n\xff,1,x\n")
    with pytest.raises(RosterError, match="not UTF-8"):
        read_roster(roster)
    with pytest.raises(RosterError, match="not a regular file"):
        read_roster(tmp_path)
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    with pytest.raises(RosterError, match="not a regular file"):   # and it does not block
        read_roster(fifo)
    with pytest.raises(RosterError, match="cannot be read"):
        read_roster(tmp_path / "absent.csv")


@pytest.mark.parametrize("argv, message", [
    (["--lms", "canvas"], "--lms canvas needs --roster FILE"),
    (["--only", "alice", "--resume"], "does not go with --resume"),
    (["--only", "alice", "--shard", "1/2", "--json", "OUT"], "does not go with --shard"),
    (["--shard", "1/2"], "--shard needs --json PATH"),
    (["--shard", "0/3", "--json", "OUT"], "K must be between 1 and 3, not 0"),
    (["--shard", "4/3", "--json", "OUT"], "K must be between 1 and 3, not 4"),
    (["--shard", "1/0", "--json", "OUT"], "N must be between 1"),
    (["--shard", "one/3", "--json", "OUT"], "--shard takes K/N"),
    (["--only", "alice", "--json", "OUT"], "no journal at"),
])
def test_bad_options_exit_2(tmp_path: Path, capsys, argv: list[str], message: str) -> None:
    klass = lms_class(tmp_path / "class")
    out = str(tmp_path / "out.json")
    assert cli.main(["grade-dir", str(klass), *[out if a == "OUT" else a for a in argv]]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_only_regrades_named_learners_in_place(graded: dict, tmp_path: Path) -> None:
    """--only bob after bob fixed his file: the class's JSON, summary and gradebooks are
    rewritten with bob's new verdict and everyone else's as it was; a name that is no folder
    is refused and changes nothing."""
    base = tmp_path
    klass = base / "class"
    shutil.copytree(graded["class"], klass)   # a class folder that moved: still its results
    for name in ("one.json", "one-summary.csv", "one-gradebook.csv", "one-canvas.csv",
                 "one-journal.jsonl"):
        shutil.copy(graded["base"] / name, base / name)
    (klass / "bob" / "ex3_bughunt_forward_noise.py").write_text(code("ex3", "solution"),
                                                                encoding="utf-8")
    before = {p.name: p.read_bytes() for p in base.iterdir() if p.is_file()}
    args = [str(klass), "--json", str(base / "one.json"), "--roster", str(graded["roster"]),
            "--lms", "canvas"]
    refused = _grade_dir(*args, "--only", "bob", "nobody", "dave/")
    assert refused.returncode == 2 and "'nobody' is not a submission folder" in refused.stderr
    assert "dave" not in refused.stderr   # a folder given as dave/ is a folder
    # the class was graded with a roster: without it, its roster entry and Canvas file would
    # silently go stale
    unrostered = _grade_dir(*args[:3], "--only", "bob")
    assert unrostered.returncode == 2 and "give --roster" in unrostered.stderr
    assert {p.name: p.read_bytes() for p in base.iterdir() if p.is_file()} == before
    done = _grade_dir(*args, "--only", "bob")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "[1/1] bob: " in done.stdout and "Regraded 1 submission(s) (bob)" in done.stdout
    now = json.loads((base / "one.json").read_text(encoding="utf-8"))
    old = graded["results"]
    assert now["bob"]["score"] == old["bob"]["score"] + 6   # ex3: 0 of 6, now 6 of 6
    assert list(now) == list(old)
    for key in ("alice", "=1+1", "carol", "dave", CLASS_ENTRY):
        assert now[key] == old[key], key
    canvas = _csv(base / "one-canvas.csv")
    old_canvas = _csv(graded["base"] / "one-canvas.csv")
    assert canvas[3][2] == "1002" and canvas[3][7] == "6" and old_canvas[3][7] == "0"
    assert canvas[3][:7] + canvas[3][8:] == old_canvas[3][:7] + old_canvas[3][8:]
    assert canvas[:3] + canvas[4:] == _csv(graded["base"] / "one-canvas.csv")[:3] + \
        _csv(graded["base"] / "one-canvas.csv")[4:]
    book = {r[0]: r for r in _csv(base / "one-gradebook.csv")}
    assert float(book["bob"][-1]) == now["bob"]["score"] and book["alice"] == \
        {r[0]: r for r in _csv(graded["base"] / "one-gradebook.csv")}["alice"]
    summary = {r[0]: r for r in _csv(base / "one-summary.csv")}
    assert summary["ex3"][8] == "2"   # passing: alice and now bob
    records = [json.loads(line) for line in (base / "one-journal.jsonl").read_text()
               .splitlines()]
    assert [r.get("submission") for r in records if "submission" in r][-1] == "bob"


# ---- item 4: shards, the cluster files, merge ---------------------------------------------
def test_a_shard_is_a_stable_share_by_name() -> None:
    assert parse_shard("2/3") == (2, 3) and parse_shard(" 1 / 1 ") == (1, 1)
    for bad in ("0/3", "3/2", "1/0", "a/3", "1-3", "", "1/3/3"):
        with pytest.raises(ShardError):
            parse_shard(bad)
    # pinned: every machine, every Python and every listing order puts a folder in one shard
    assert [shard_of(k, 3) for k in ("alice", "bob", "=1+1", "carol", "dave")] == \
        [3, 3, 1, 3, 2]
    names = [f"s{i:03d}" for i in range(300)]
    for count in (1, 2, 3, 7):
        shares = {k: [n for n in names if shard_of(n, count) == k]
                  for k in range(1, count + 1)}
        assert sorted(n for share in shares.values() for n in share) == names
        assert all(shares.values())   # 300 names: no shard is left empty


def _sbatch_array() -> int:
    """N, from the script's `#SBATCH --array=1-N` line."""
    lines = [line for line in SBATCH.read_text().splitlines() if line.startswith("#SBATCH")]
    arrays = [re.fullmatch(r"#SBATCH --array=1-(\d+)", line) for line in lines
              if "--array" in line]
    assert len(arrays) == 1 and arrays[0], "one #SBATCH --array=1-N line"
    return int(arrays[0].group(1))


def test_the_sbatch_script_is_a_job_array_of_shards() -> None:
    assert subprocess.run(["bash", "-n", str(SBATCH)], capture_output=True).returncode == 0
    text = SBATCH.read_text()
    assert text.startswith("#!/bin/bash\n")
    # every #SBATCH line comes before the first command (sbatch stops reading them there)
    body = [line for line in text.splitlines() if line and not line.startswith("#")]
    assert text.index(body[0]) > text.rindex("#SBATCH")
    assert _sbatch_array() >= 2
    assert 'K="${SLURM_ARRAY_TASK_ID:' in text and 'N="${SLURM_ARRAY_TASK_COUNT:' in text
    assert '--shard "$K/$N"' in text
    # an array of another range than 1-N is refused before anything is graded
    env = {**_env(), "COURSE": str(ROOT), "CLASS": "/nonexistent", "OUT": "/nonexistent",
           "SLURM_ARRAY_TASK_ID": "0", "SLURM_ARRAY_TASK_COUNT": "3",
           "SLURM_ARRAY_TASK_MIN": "0", "SLURM_ARRAY_TASK_MAX": "2"}
    wrong = subprocess.run(["bash", str(SBATCH)], env=env, capture_output=True, text=True,
                           timeout=60)
    assert wrong.returncode == 2 and "--array=1-N (got 0-2)" in wrong.stderr


def _job() -> dict:
    return yaml.safe_load(JOB.read_text())


def test_the_kubernetes_manifest_is_an_indexed_job_of_shards() -> None:
    job = _job()
    assert job["apiVersion"] == "batch/v1" and job["kind"] == "Job"
    spec = job["spec"]
    assert spec["completionMode"] == "Indexed"
    (container,) = spec["template"]["spec"]["containers"]
    env = {e["name"]: e["value"] for e in container["env"]}
    assert int(env["SHARDS"]) == spec["completions"] >= 2
    assert spec["template"]["spec"]["restartPolicy"] in ("Never", "OnFailure")
    script = container["args"][0]
    assert container["command"] == ["/bin/bash", "-c"]
    assert "JOB_COMPLETION_INDEX" in script and '--shard "$K/$N"' in script
    assert subprocess.run(["bash", "-n", "-c", script], capture_output=True).returncode == 0


def _run_shards(graded: dict, out: Path, how: str) -> list[Path]:
    """Run every shard of the class as a local process, as Slurm runs the array's tasks (the
    sbatch script with the task's variables) or as Kubernetes runs the Indexed Job's pods
    (the container's command with its env and JOB_COMPLETION_INDEX)."""
    common = {**_env(), "COURSE": str(ROOT), "CLASS": str(graded["class"]), "OUT": str(out),
              "PYTHON": sys.executable}
    runs = []
    if how == "slurm":
        count = _sbatch_array()
        for task in range(1, count + 1):
            env = {**common, "SLURM_ARRAY_TASK_ID": str(task),
                   "SLURM_ARRAY_TASK_COUNT": str(count), "SLURM_ARRAY_TASK_MIN": "1",
                   "SLURM_ARRAY_TASK_MAX": str(count), "SLURM_CPUS_PER_TASK": "1"}
            runs.append(subprocess.run(["bash", str(SBATCH), "--roster",
                                        str(graded["roster"])], env=env, cwd=out.parent,
                                       capture_output=True, text=True, timeout=600))
    else:
        job = _job()
        (container,) = job["spec"]["template"]["spec"]["containers"]
        env = {e["name"]: e["value"] for e in container["env"]}
        count = job["spec"]["completions"]
        for index in range(count):
            runs.append(subprocess.run(
                [*container["command"], container["args"][0]], cwd=out.parent,
                env={**common, "SHARDS": env["SHARDS"], "JOB_COMPLETION_INDEX": str(index)},
                capture_output=True, text=True, timeout=600))
    for run in runs:
        assert run.returncode in (0, 1), run.stdout + run.stderr
        assert "Traceback" not in run.stderr
    files = sorted(out.glob(f"shard-*-of-{count}.json"))
    assert len(files) == count
    return files


def _merge(files: list[Path], out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graders", "merge", *map(str, files), "--json",
                           str(out), *extra], cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def slurm_shards(graded: dict, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return _run_shards(graded, tmp_path_factory.mktemp("slurm") / "results", "slurm")


def test_slurm_shards_merged_are_one_run(graded: dict, slurm_shards: list[Path],
                                         tmp_path: Path) -> None:
    one = graded["base"]
    shards = [json.loads(p.read_text(encoding="utf-8")) for p in slurm_shards]
    graded_keys = [k for s in shards for k in learners_of(s)]
    assert sorted(graded_keys) == sorted(learners_of(graded["results"]))   # no overlap, all
    assert [s[CLASS_ENTRY]["shard"]["index"] for s in shards] == [1, 2, 3]
    merged = tmp_path / "class.json"
    done = _merge(slurm_shards, merged, "--lms", "canvas")
    assert done.returncode == 1, done.stdout + done.stderr
    got = json.loads(merged.read_text(encoding="utf-8"))
    assert list(got) == list(graded["results"])
    mine, theirs = got.pop(CLASS_ENTRY), dict(graded["results"]).pop(CLASS_ENTRY)
    assert {**mine["roster"], "file": ""} == {**theirs["roster"], "file": ""}
    assert _untimed(got) == _untimed(learners_of(graded["results"]))
    for suffix in ("summary.csv", "gradebook.csv", "canvas.csv"):
        assert (tmp_path / f"class-{suffix}").read_bytes() == \
            (one / f"one-{suffix}").read_bytes(), suffix
    # the merged class can be regraded in place later: its journal is the class's
    assert (tmp_path / "class-journal.jsonl").read_text().count('"submission"') == 5


def test_kubernetes_pods_merged_are_one_run(graded: dict, tmp_path: Path) -> None:
    files = _run_shards(graded, tmp_path / "results", "kubernetes")
    merged = tmp_path / "class.json"
    done = _merge(files, merged)
    assert done.returncode == 1, done.stdout + done.stderr
    assert _untimed(json.loads(merged.read_text(encoding="utf-8"))) == \
        _untimed(learners_of(graded["results"]))   # the pods were given no roster
    assert (tmp_path / "class-summary.csv").read_bytes() == \
        (graded["base"] / "one-summary.csv").read_bytes()


def _edited(path: Path, target: Path, edit) -> Path:
    data = json.loads(path.read_text(encoding="utf-8"))
    edit(data)
    target.write_text(json.dumps(data), encoding="utf-8")
    return target


def _course(field: str, value):
    def edit(data: dict) -> None:
        data[CLASS_ENTRY]["shard"]["course"][field] = value
    return edit


def test_merge_refuses_shards_that_do_not_join(graded: dict, slurm_shards: list[Path],
                                               tmp_path: Path, capsys) -> None:
    one, two, three = slurm_shards
    cases = [
        ([one, two], "shard(s) 3/3 missing"),
        ([one, two, three, two], "shard 2/3 is given twice"),
        ([one, two, graded["json"]], "is not a shard's results"),
        ([one, two, _edited(three, tmp_path / "i.json", lambda d: d[CLASS_ENTRY]["shard"]
                            .update(index="3"))], "is not a shard's results"),
        ([one, two, _edited(three, tmp_path / "v.json", _course("code_sha256", "0" * 64))],
         "different harness code (grader version)"),
        ([one, two, _edited(three, tmp_path / "k.json", _course("key", "0" * 16))],
         "different grading-key fingerprint"),
        ([one, two, _edited(three, tmp_path / "e.json", _course("exercises", []))],
         "different exercise set"),
        ([one, two, _edited(three, tmp_path / "t.json", _course("timeout", 5.0))],
         "different timeout"),
        ([one, _edited(two, tmp_path / "n.json",
                       lambda d: d[CLASS_ENTRY]["shard"].update(count=4))],
         "shards of different gradings"),
        ([one, two, _edited(three, tmp_path / "o.json", lambda d: d[CLASS_ENTRY]["shard"]
                            .update(graded=d[CLASS_ENTRY]["shard"]["graded"] + ["dave"]))],
         "overlapping shards"),
        ([one, two, _edited(three, tmp_path / "r.json", lambda d: d[CLASS_ENTRY]
                            .update(roster=None))], "different rosters"),
        ([one, two, _edited(three, tmp_path / "s.json", lambda d: d[CLASS_ENTRY]["shard"]
                            .update(complete=False, records={}))],
         "was stopped before it graded 3 of its 3 folder(s)"),
    ]
    for files, message in cases:
        out = tmp_path / "merged.json"
        code_ = cli.main(["merge", *map(str, files), "--json", str(out)])
        err = capsys.readouterr().err
        assert code_ == 2 and message in err and "Traceback" not in err, (message, err)
        assert not out.exists(), message
