"""The learner release (`python -m graders release --out DIR`): written from this checkout into a
temporary folder, searched for everything that would give an answer away (every stored
variant's and solution's code, the grading key, the answer digests of every letter, the sealed
explanations whole, line by line and unsealed), and used as a learner uses it, with the
release as the current folder and the only code on the path: predict + check settle ex1
without any key, `pytest -k ex3` grades the stub and a fix, `hint`, `run`, `status` and the
page build work."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from graders.authoring.release import ReleaseError, release_content, strip_answers
from graders.metadata import find_exercises
from graders.predict.keys import answer_digest, is_intended, unseal
from graders.profiles import KEY_FILE
from tests import ROOT

SOLUTIONS = ROOT / "exercises" / "solutions"


def learner_env(release: Path) -> dict[str, str]:
    """The environment a learner in the release has: the release alone on the path, none of
    the harness's test settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("Z2R_", "HYPOTHESIS"))}
    env["PYTHONPATH"] = str(release)
    return env


def in_release(release: Path, *argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], cwd=release, env=learner_env(release),
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def release(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # the course key exists in an instructor's checkout once anything was graded: make sure
    # it does here, so the search below has a key to look for
    subprocess.run([sys.executable, "-c", "import sys; from pathlib import Path; from "
                    "graders.profiles import use_course_key; use_course_key(Path(sys.argv[1]))",
                    str(ROOT)], cwd=ROOT, check=True, timeout=120)
    out = tmp_path_factory.mktemp("release") / "chapter-1.4"
    done = subprocess.run([sys.executable, "-m", "graders", "release", "--out", str(out),
                           "--git"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def release_files(release: Path) -> dict[str, str]:
    return {p.relative_to(release).as_posix(): p.read_bytes().decode("utf-8", "replace")
            for p in release.rglob("*") if p.is_file() and ".git" not in p.relative_to(
                release).parts}


def forbidden() -> dict[str, str]:
    """Computed here, independently of the release module: {text: what it is}."""
    found: dict[str, str] = {}
    stub_text = "".join(e.path.read_text(encoding="utf-8") for e in find_exercises(ROOT))
    for path in sorted(SOLUTIONS.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT).as_posix()
        found[source.strip()] = rel
        try:
            tree = ast.parse(source)
        except SyntaxError:
            continue
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                segment = ast.get_source_segment(source, node)
                if segment and segment not in stub_text:   # the learner's own stub is no leak
                    found[segment] = f"{rel}: {node.name}"
    found[(ROOT / KEY_FILE).read_text().strip()] = KEY_FILE
    for exercise in find_exercises(ROOT):
        meta = exercise.meta
        if exercise.kind != "predict":
            continue
        blob = meta["explanation_sealed"]
        found[blob] = f"{exercise.id} sealed explanation"
        for line in re.findall(r'"([A-Za-z0-9+/=]{40,})"', exercise.path.read_text()):
            found[line] = f"{exercise.id} sealed explanation, one line"
        for choice in exercise.choices:
            found[answer_digest(exercise.id, meta["answer_salt"], choice)] = \
                f"{exercise.id} digest of {choice}"
            text = unseal(blob, exercise.id, meta["answer_salt"], choice)
            if text:
                found[text.strip()] = f"{exercise.id} explanation"
                found[text.strip()[:80]] = f"{exercise.id} explanation's start"
    return found


def fixed(stub: str, function: str, solution: Path) -> str:
    """The stub with `function` replaced by the solution's: the file a learner who fixed it
    holds (the metadata literals stay)."""
    def span(source: str) -> tuple[int, int]:
        node = next(n for n in ast.parse(source).body
                    if isinstance(n, ast.FunctionDef) and n.name == function)
        return node.lineno - 1, node.end_lineno
    source = solution.read_text()
    first, last = span(source)
    body = source.splitlines(keepends=True)[first:last]
    lines = stub.splitlines(keepends=True)
    first, last = span(stub)
    return "".join(lines[:first] + body + lines[last:])


# ---- what is in it -------------------------------------------------------------------------------
def test_the_release_holds_no_answer(release: Path) -> None:
    files = release_files(release)
    secrets = forbidden()
    assert len([s for s in secrets.values() if "solutions/" in s]) >= 30  # the variants counted
    hits = [f"{rel}: {what}" for rel, text in files.items() for secret, what in secrets.items()
            if secret in text]
    assert hits == []
    assert not any(rel.startswith(("exercises/solutions/", "tests/", "bench/", ".ci/"))
                   for rel in files)
    assert KEY_FILE not in files
    for rel in ("exercises/suggested/ex1_predict_multimodality.py",
                "exercises/suggested/ex2_predict_denoising_steps.py"):
        tree = ast.parse(files[rel])
        names = {t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
                 if isinstance(t, ast.Name)}
        assert "CLAIMS" not in names and "PREDICATES" in names, rel
        meta = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                    and getattr(n.targets[0], "id", "") == "EXERCISE")
        assert not {"answer_salt", "answer_sha256", "explanation_sealed"} & set(meta), rel
        assert meta["choices"] and meta["prompt"]
    # what a learner needs is there, and the release is one git commit of exactly its files
    for rel in ("conftest.py", "pyproject.toml", "reference/diffusion.py", "chapter/chapter.md",
                "graders/cli.py", "site_render/build.py", "RELEASE.md",
                "exercises/suggested/ex3_bughunt_forward_noise.py"):
        assert rel in files, rel
    tracked = subprocess.run(["git", "-C", str(release), "ls-files"], capture_output=True,
                             text=True, check=True).stdout.split()
    assert sorted(tracked) == sorted(files)


def test_a_used_or_misplaced_out_is_refused(tmp_path: Path) -> None:
    used = tmp_path / "used"
    used.mkdir()
    (used / "notes.txt").write_text("mine")
    for out, says in ((used, "not empty"), (ROOT / "outputs" / "release-here", "inside")):
        done = subprocess.run([sys.executable, "-m", "graders", "release", "--out", str(out)],
                              cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert done.returncode == 2 and says in done.stderr, done.stderr
    assert [p.name for p in used.iterdir()] == ["notes.txt"]
    assert not (ROOT / "outputs" / "release-here").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def test_drafts_tests_and_solutions_stay_out(tmp_path: Path) -> None:
    """A checkout with a generator draft, a solution and a test: none reaches the release, and
    a predict file loses its key, its sealed text and its CLAIMS."""
    repo = tmp_path / "course"
    ex1 = (ROOT / "exercises" / "suggested" / "ex1_predict_multimodality.py").read_text()
    draft = ('EXERCISE = {"id": "ex5", "title": "t", "kind": "bughunt", "points": 1}\n'
             'PROMOTION = None\nDRAFT = {"generator": 1, "kind": "bughunt"}\n')
    for rel, text in {"exercises/suggested/ex1_predict_multimodality.py": ex1,
                      "exercises/suggested/ex5_bughunt_x.py": draft,
                      "exercises/solutions/ex5/solution.py": "def f():\n    return 1\n",
                      "tests/test_x.py": "def test_x():\n    assert 'B'\n",
                      "README.md": "hello\n"}.items():
        (repo / rel).parent.mkdir(parents=True, exist_ok=True)
        (repo / rel).write_text(text)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "add", "-A"], check=True)
    content = release_content(repo)
    assert sorted(content) == ["README.md", "exercises/suggested/ex1_predict_multimodality.py"]
    stripped = content["exercises/suggested/ex1_predict_multimodality.py"].decode()
    assert "answer_sha256" not in stripped and "CLAIMS" not in stripped
    assert "def choice_b" in stripped and "def radii" not in stripped
    with pytest.raises(ReleaseError, match="own"):
        strip_answers('EXERCISE = {"id": "ex9", "answer_salt": "x", "answer_sha256": "y"}\n')


def test_a_drafts_record_stays_behind_and_the_search_finds_it_planted(tmp_path: Path) -> None:
    """A promoted draft is handed out without its record; a draft nobody promoted stays out;
    exercises/drafts/ never reaches the release. Planted back (the record's text in a page
    source, the change it names in a stub, a DRAFT literal in the exercise file, the record
    file itself), each is a leak that refuses the release."""
    import json

    from graders.authoring.release import leaks, secrets_of
    repo = tmp_path / "course"
    head = ('"""A drafted bug hunt."""\n\nEXERCISE = {"id": "ID", "title": "t", "kind": "bughunt",'
            ' "points": 1, "prompt": "p", "hint": "h", "function": "f",\n            "grader": '
            '"graders.properties.forward_noise"}\nPROMOTION = PROMO\n\n\ndef f(acp):\n'
            '    return 1 - acp\n')
    record = {"generator": "draft bughunt 1", "kind": "bughunt",
              "mutation": {"function": "q_sample", "operator": "drop_sqrt",
                           "before": "(1 - acp) ** 0.5", "after": "1 - acp", "line": 2},
              "measurements": {"ring_hit": [0.2, 0.3]}, "overlaps": []}
    files = {"exercises/promoted/ex5_bughunt_x.py": head.replace("ID", "ex5").replace(
                 "PROMO", '{"date": "2026-12-22"}'),
             "exercises/suggested/ex6_bughunt_y.py": head.replace("ID", "ex6").replace(
                 "PROMO", "None"),
             "README.md": "hello\n"}
    for exercise_id, name in (("ex5", "ex5_bughunt_x.py"), ("ex6", "ex6_bughunt_y.py")):
        files[f"exercises/drafts/{exercise_id}.json"] = json.dumps(
            {"exercise": exercise_id, "file": name, **record}, indent=1) + "\n"
    for rel, text in files.items():
        (repo / rel).parent.mkdir(parents=True, exist_ok=True)
        (repo / rel).write_text(text)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "add", "-A"], check=True)
    content = release_content(repo)
    assert sorted(content) == ["README.md", "exercises/promoted/ex5_bughunt_x.py"]
    secrets = secrets_of(repo)
    assert leaks(content, secrets, repo) == []
    planted = {
        "README.md": files["exercises/drafts/ex5.json"],
        "chapter/notes.md": "The fix: `(1 - acp) ** 0.5` -> `1 - acp`.\n",
        "exercises/promoted/ex5_bughunt_x.py": files["exercises/promoted/ex5_bughunt_x.py"]
        + "\nDRAFT = " + repr(record) + "\n",
        "exercises/drafts/ex6.json": "{}\n"}
    for rel, text in planted.items():
        found = leaks({**content, rel: text.encode()}, secrets, repo)
        assert found and all(problem.startswith(rel) for problem in found), (rel, found)
    assert "holds the draft record exercises/drafts/ex5.json" in " ".join(
        leaks({**content, "README.md": planted["README.md"].encode()}, secrets, repo))
    assert "it names the fix" in " ".join(leaks(
        {**content, "chapter/notes.md": planted["chapter/notes.md"].encode()}, secrets, repo))


# ---- used as a learner uses it ------------------------------------------------------------
@pytest.mark.child
def test_predict_then_check_settles_without_the_key(release: Path) -> None:
    done = in_release(release, "-m", "graders", "predict", "ex1", "B")
    assert done.returncode == 0, done.stdout + done.stderr
    assert (release / "predictions" / "ex1.json").is_file()   # committed, not git-ignored
    ignored = subprocess.run(["git", "-C", str(release), "check-ignore", "-q",
                              "predictions/ex1.json"])
    assert ignored.returncode == 1
    done = in_release(release, "-m", "graders", "check", "ex1")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "ex1: checked (1/1 points)" in done.stdout
    outcome = re.search(r"^Outcome: ([ABC]) ", done.stdout, re.M).group(1)
    course = next(e for e in find_exercises(ROOT) if e.id == "ex1")
    assert is_intended(course.meta, outcome)   # the predicates found the intended outcome
    assert "chapter page explains this outcome" in done.stdout
    status = in_release(release, "-m", "graders", "status")
    assert re.search(r"^ex1\s+predict\s+checked", status.stdout, re.M), status.stdout


@pytest.mark.child
def test_pytest_hint_run_and_the_page_work(release: Path) -> None:
    ex3 = release / "exercises" / "suggested" / "ex3_bughunt_forward_noise.py"
    stub = ex3.read_text()
    done = in_release(release, "-m", "pytest", "-k", "ex3", "-q", "-p", "no:cacheprovider")
    assert done.returncode == 1 and "not attempted" in done.stdout, done.stdout
    hint = in_release(release, "-m", "graders", "hint", "ex3")
    assert hint.returncode == 0 and "hint step 1" in hint.stdout, hint.stdout + hint.stderr
    try:
        ex3.write_text(fixed(stub, "forward_noise", SOLUTIONS / "ex3" / "solution.py"))
        done = in_release(release, "-m", "pytest", "-k", "ex3", "-q", "-p", "no:cacheprovider")
        assert done.returncode == 0 and "ex3: passing" in done.stdout, done.stdout + done.stderr
        run = in_release(release, "-m", "graders", "run", "ex3")
        assert run.returncode == 0 and "your forward_noise" in run.stdout, run.stdout + run.stderr
    finally:
        ex3.write_text(stub)
    page = in_release(release, "-m", "site_render", "build")
    assert page.returncode == 0, page.stdout + page.stderr
    html = (release / "build" / "site" / "index.html").read_text()
    assert "ex1" in html and "<details" in html
    check = in_release(release, "-m", "site_render", "check")
    assert check.returncode == 0, check.stdout + check.stderr
