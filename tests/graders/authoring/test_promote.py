"""`python -m graders promote`: the evidence gate and the atomic move, always in scratch clones of
the repository (never the working tree). End to end once per exercise through the CLI (small
seed budgets), the refusals on doctored copies, and the move's atomicity under failures,
Ctrl-C and a kill, with the slow gate replaced by a passing stand-in."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from graders.authoring import evidence, evidence_code, evidence_predict, transaction
from graders.authoring import promote as promote_module
from graders.metadata.files import read_literal, set_literal
from tests import ROOT

PY = sys.executable
ENV = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "GIT_AUTHOR_NAME": "Test Instructor",
       "GIT_AUTHOR_EMAIL": "instructor@example.org", "GIT_COMMITTER_NAME": "Test Instructor",
       "GIT_COMMITTER_EMAIL": "instructor@example.org"}
ENV.pop("HYPOTHESIS_PROFILE", None)
FILES = {"ex1": "ex1_predict_multimodality.py", "ex2": "ex2_predict_denoising_steps.py",
         "ex3": "ex3_bughunt_forward_noise.py", "ex4": "ex4_completion_reverse_step.py"}


def git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=repo, env=ENV, capture_output=True, text=True)
    assert done.returncode == 0, f"git {' '.join(args)}: {done.stderr}"
    return done.stdout


def cli(repo: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """`python -m graders ARGS` inside the scratch repository (its own graders, reference)."""
    return subprocess.run([PY, "-m", "graders", *args], cwd=repo, env=ENV, capture_output=True,
                          text=True, timeout=timeout)


def _consistent_chapter(repo: Path) -> None:
    """Make the scratch chapter agree with the scratch's code when the committed one does not
    (while someone's reference change awaits its blessing): re-bless the ledger, re-stamp the
    figures' code identity, set MEASURED rows of another config to PENDING. Only the scratch
    copy is touched; the test is about promotion, not about the chapter's blessing state."""
    check = [PY, "-m", "site_render", "--root", str(repo), "check"]
    if subprocess.run(check, cwd=repo, env=ENV, capture_output=True).returncode == 0:
        return
    subprocess.run([PY, "-m", "site_render", "--root", str(repo), "bless"], cwd=repo, env=ENV,
                   capture_output=True, check=True)
    import dataclasses

    from site_render.project import (
        config_hash,
        figure_identity,
        load_chapter,
        read_wallclock,
        write_wallclock,
    )
    chapter = load_chapter(repo)
    for name in chapter.figure_names:
        path = chapter.path(chapter.figure_rel(name))
        data = json.loads(path.read_text(encoding="utf-8"))
        data["provenance"].update(figure_identity(chapter, name))
        path.write_text(json.dumps(data), encoding="utf-8")
    current = config_hash(chapter)
    rows = [r if r.status != "MEASURED" or r.config_hash == current else dataclasses.replace(
        r, minutes="", config_hash="", commit="", date="", status="PENDING")
        for r in read_wallclock(chapter)]
    write_wallclock(chapter, rows)
    done = subprocess.run(check, cwd=repo, env=ENV, capture_output=True, text=True)
    assert done.returncode == 0, f"the scratch chapter still drifts:\n{done.stderr}"


def make_repo(base: Path) -> Path:
    """A clone of the committed repository with the working tree's graders/ and exercises/
    (the code under test), its chapter consistent, everything committed."""
    repo = base / "repo"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(repo)], env=ENV, check=True)
    for folder in ("graders", "exercises"):
        shutil.rmtree(repo / folder)
        shutil.copytree(ROOT / folder, repo / folder,
                        ignore=shutil.ignore_patterns("__pycache__", ".promotion-journal.json*"))
    _consistent_chapter(repo)
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "--allow-empty", "-m", "scratch: the code under test")
    return repo


def snapshot(repo: Path) -> dict:
    """Everything a promotion may touch: HEAD, the index and status, exercises/ byte for byte."""
    files = {p.relative_to(repo).as_posix(): (hashlib.sha256(p.read_bytes()).hexdigest(),
                                              p.stat().st_mode)
             for p in sorted((repo / "exercises").rglob("*"))
             if p.is_file() and "__pycache__" not in p.parts}
    return {"head": git(repo, "rev-parse", "HEAD"),
            "status": git(repo, "status", "--porcelain", "--untracked-files=all"),
            "index": git(repo, "ls-files", "-s", "exercises"), "files": files,
            "dirs": sorted(p.name for p in (repo / "exercises").iterdir())}


def digest_of(report: str) -> str:
    found = re.search(r"Evidence digest: sha256:([0-9a-f]{64})", report)
    assert found, report
    return found.group(1)


@pytest.fixture(scope="module")
def shared_repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_repo(tmp_path_factory.mktemp("promote"))


# ---- end to end, through the CLI -------------------------------------------------------------
def _learners_reach(repo: Path, exercise_id: str, name: str, status: str) -> None:
    rel = f"exercises/{status}/{name}"
    collected = subprocess.run([PY, "-m", "pytest", "--collect-only", "-q", "-k", exercise_id],
                               cwd=repo, env=ENV, capture_output=True, text=True)
    assert f"{rel}::{exercise_id}" in collected.stdout, collected.stdout + collected.stderr
    out = repo / "build" / "page-check"
    built = subprocess.run([PY, "-m", "site_render", "build", "--out", str(out)], cwd=repo,
                           env=ENV, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    html = (out / "index.html").read_text(encoding="utf-8")
    tag = re.search(rf'<article class="([^"]*)" id="exercise-{exercise_id}"', html)
    assert tag and status in tag.group(1).split()


def promote_and_check(repo: Path, exercise_id: str, name: str, dry_digest: str | None = None
                      ) -> str:
    """`promote EX --seeds 2` for real on the committed scratch repository, and everything a
    promotion must leave: the six items, the file moved with only its PROMOTION literal
    added, one commit holding exactly the move, learners finding it, a second promotion
    refused; returns the gate's report. Used for one exercise of each kind: ex1 here (a dry
    run first, `dry_digest`) and a drafted bug hunt in test_draft_bughunt.py."""
    before = snapshot(repo)
    source = repo / "exercises" / "suggested" / name
    original = source.read_bytes()
    done = cli(repo, "promote", exercise_id, "--seeds", "2")
    assert done.returncode == 0, done.stdout + done.stderr
    for item in range(1, 7):
        assert f"[ok]   {item}." in done.stdout, done.stdout
    assert "Promoted:" in done.stdout
    target = repo / "exercises" / "promoted" / name
    assert not source.exists() and target.is_file()
    record = read_literal(target, "PROMOTION")
    assert record["evidence_sha256"] == digest_of(done.stdout)
    if dry_digest:  # no timings in the digest: the same evidence twice gives the same digest
        assert record["evidence_sha256"] == dry_digest
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", record["date"])
    assert record["source_sha256"] == hashlib.sha256(original).hexdigest()
    assert record["seeds"] and len(record["seeds"]) == 2
    # Only the PROMOTION literal changed; every other byte of the file is as it was.
    expected = Path(str(target) + ".expected")
    expected.write_bytes(original)
    set_literal(expected, "PROMOTION", record)
    assert target.read_bytes() == expected.read_bytes()
    expected.unlink()

    # One commit holding exactly the move, the trailer naming it; nothing else left over.
    assert git(repo, "rev-parse", "HEAD~1").strip() == before["head"].strip()
    changed = git(repo, "show", "--name-status", "--format=", "HEAD").split("\n")
    assert changed[0].startswith("R") and name in changed[0]
    assert f"Z2R-Promotion: promote {exercise_id}" in git(repo, "log", "-1", "--format=%B")
    assert git(repo, "status", "--porcelain", "--untracked-files=all") == ""
    _learners_reach(repo, exercise_id, name, "promoted")
    solution = repo / "exercises" / "solutions" / exercise_id / "solution.py"
    if solution.is_file():  # a code exercise: its reference solution passes where it now is
        checked = cli(repo, "check", exercise_id, "--impl", str(solution))
        assert checked.returncode == 0 and f"{exercise_id}: passing" in checked.stdout

    again = cli(repo, "promote", exercise_id)  # already promoted: bad usage, says how to undo
    assert again.returncode == 2 and f"promote --undo {exercise_id}" in again.stderr
    return done.stdout


# A predict-then-run exercise end to end, its dry run first (a dry run changes nothing, and the
# same evidence gives the same digest). The code exercises' gate runs end to end on a drafted bug
# hunt (test_draft_bughunt.py); the stored matrices of ex3 and ex4 are graded in
# tests/graders/authoring/test_variants.py, and ex2's authoring checks in test_predict.py.
@pytest.mark.child
def test_promotion_end_to_end(shared_repo: Path) -> None:
    repo = shared_repo
    before = snapshot(repo)
    dry = cli(repo, "promote", "ex1", "--dry-run", "--seeds", "2")
    assert dry.returncode == 0, dry.stdout + dry.stderr
    assert "[FAIL]" not in dry.stdout and dry.stdout.count("[ok]") == 6
    assert "Dry run: every item holds; nothing was changed." in dry.stdout
    assert snapshot(repo) == before  # a dry run changes nothing
    promote_and_check(repo, "ex1", FILES["ex1"], dry_digest=digest_of(dry.stdout))


@pytest.mark.child
def test_undo_returns_a_promoted_exercise(quick_repo: Path) -> None:
    repo = quick_repo
    assert promote_module.promote("ex4", repo, say=lambda _: None) == 0  # the quick gate
    target = repo / "exercises" / "promoted" / FILES["ex4"]
    assert target.is_file()
    head = git(repo, "rev-parse", "HEAD").strip()
    dry = cli(repo, "promote", "--undo", "ex4", "--dry-run")
    assert dry.returncode == 0 and "nothing was changed" in dry.stdout
    assert target.exists() and git(repo, "rev-parse", "HEAD").strip() == head
    done = cli(repo, "promote", "--undo", "ex4")
    assert done.returncode == 0, done.stdout + done.stderr
    back = repo / "exercises" / "suggested" / FILES["ex4"]
    assert back.is_file() and not target.exists()
    assert read_literal(back, "PROMOTION", "absent") is None
    assert "Z2R-Promotion: undo ex4" in git(repo, "log", "-1", "--format=%B")
    assert git(repo, "status", "--porcelain", "--untracked-files=all") == ""
    _learners_reach(repo, "ex4", FILES["ex4"], "suggested")


# ---- refusals ----------------------------------------------------------------------------------
def _trim_variants(repo: Path, exercise_id: str, keep: set[str]) -> None:
    """A smaller stored matrix, so a refusal test pays seconds, not the whole matrix."""
    for path in (repo / "exercises" / "solutions" / exercise_id).iterdir():
        if path.name.split(".")[0] not in keep:
            path.unlink()


@pytest.mark.child
def test_a_passing_stub_and_a_surviving_variant_are_refused(tmp_path: Path) -> None:
    """Items 1 and 2 of a code exercise's gate, run in this process on a scratch tree whose
    stub passes and whose matrix has a survivor. (How a refusal is reported and that it
    changes nothing: the predict refusal below, through the CLI.)"""
    from graders.authoring.variants import find_variants, solutions_folder
    from graders.grading import suite_for
    from graders.metadata import get_exercise
    repo = make_repo(tmp_path)
    _trim_variants(repo, "ex3", {"solution", "correct_torch_sqrt", "wrong_swapped", "wrong_sign",
                                 "wrong_no_roots"})
    folder = repo / "exercises" / "solutions" / "ex3"
    survivor = (folder / "correct_torch_sqrt.py").read_text().replace(
        '"expect": "pass", "kind": "correct"', '"expect": "fail", "kind": "wrong", '
        '"killed_by": ["agrees_with_reference"]')
    assert survivor != (folder / "correct_torch_sqrt.py").read_text()
    (folder / "wrong_survivor.py").write_text(survivor)
    stub = repo / "exercises" / "suggested" / FILES["ex3"]
    stub.write_text(stub.read_text().replace("(1 - acp) * noise", "(1 - acp) ** 0.5 * noise"))
    exercise = get_exercise("ex3", repo)
    context = evidence_code.CodeContext(exercise, repo, [0, 1], suite_for(exercise),
                                        find_variants("ex3", solutions_folder(repo)))
    items = evidence.run_checks(evidence_code.CODE_CHECKS[:2], context)
    report = "\n".join(line for item in items for line in item.lines())
    assert "[FAIL] 1. stub fails, solution passes" in report
    assert "the stub already passes" in report
    assert "[FAIL] 2. kill matrix" in report and "wrong_survivor" in report
    assert "what to do: wrong_survivor: make a check kill it" in report
    assert [p.name for p in folder.iterdir() if p.name.startswith("wrong_survivor")] == \
        ["wrong_survivor.py"]


@pytest.mark.child
def test_an_ambiguous_predict_outcome_is_refused(tmp_path: Path) -> None:
    repo = make_repo(tmp_path)
    path = repo / "exercises" / "suggested" / FILES["ex1"]
    text = path.read_text()
    doctored = text.replace('    """both models cover >= 7 of 8 sectors, and the regression no '
                            'more than diffusion"""\n', '    """always"""\n    return True\n')
    assert doctored != text
    path.write_text(doctored)
    git(repo, "commit", "-q", "-am", "scratch: choice A always holds")
    before = snapshot(repo)
    done = cli(repo, "promote", "ex1", "--seeds", "2")
    assert done.returncode == 1, done.stdout + done.stderr
    report = done.stdout
    assert "[FAIL] 2. choices exclusive" in report and "make the PREDICATES" in report
    assert "[FAIL] 3." in report and "2 choices hold (A, B): ambiguous" in report
    assert "[ok]   4." in report and "[ok]   6." in report  # the other items are still shown
    assert "Not promoted" in report and "the tree is unchanged" in report
    assert snapshot(repo) == before


def _assert_unusable(items: list, why: str, fix: str) -> None:
    assert [(i.number, i.key) for i in items] == [
        (1, "stub_and_solution"), (2, "kill_matrix"), (3, "stable"), (4, "metadata"),
        (5, "time_budget")]
    for item in items[:3]:
        assert not item.ok and why in item.details[0] and item.fixes == [fix]
    assert items[3].ok, "the metadata is still read and reported"
    assert not items[4].ok and items[4].details == ["not measured: nothing can be graded"]


@pytest.mark.child
def test_an_unusable_grader_or_exercise_fails_items_1_to_3(tmp_path: Path) -> None:
    """In-process, no scratch repository: a malformed stored variant, and a predict exercise
    that cannot be imported, each fail items 1-3 with the reason and leave 5 unmeasured."""
    from graders.metadata import get_exercise, read_exercise

    variants = tmp_path / "exercises" / "solutions" / "ex3"
    variants.mkdir(parents=True)
    (variants / "wrong_malformed.py").write_text('VARIANT = {"expect": "maybe"}\n')
    items = evidence_code.code_evidence(get_exercise("ex3"), tmp_path, seeds=[0, 1])
    _assert_unusable(items, "VARIANT must be a dict", "fix the grader or its variants first")
    assert [i.title for i in items[:3]] == [c.title for c in evidence_code.CODE_CHECKS[:3]]

    folder = tmp_path / "exercises" / "suggested"
    folder.mkdir(parents=True)
    broken = folder / FILES["ex1"]
    broken.write_text((ROOT / "exercises" / "suggested" / FILES["ex1"]).read_text()
                      + '\nraise RuntimeError("broken on import")\n')
    items = evidence_predict.predict_evidence(read_exercise(broken, "suggested", tmp_path),
                                            seeds=[0, 1], work=tmp_path / "work")
    _assert_unusable(items, "broken on import", "fix the exercise file first")
    assert [i.title for i in items[:3]] == [c.title for c in evidence_predict.PREDICT_CHECKS[:3]]


@pytest.mark.child
def test_bad_usage_exits_2(shared_repo: Path) -> None:
    for args, message in ((["promote", "ex9"], "no exercise 'ex9'"),
                          (["promote", "ex2", "--seeds", "1"], "--seeds must be at least 2"),
                          (["promote", "--undo", "ex1", "--seeds", "3"], "not to --undo")):
        done = cli(shared_repo, *args)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert "Traceback" not in done.stderr


# ---- the move itself: atomic under failure, Ctrl-C and a kill ---------------------------------
def passing_evidence(exercise, root, seeds=None):
    """Stands in for the slow gate: items 1-5 hold (the move is what these tests are about)."""
    items = [evidence.Item(n, key, key) for n, key in enumerate(
        ("stub_and_solution", "kill_matrix", "stable", "metadata", "time_budget"), start=1)]
    return evidence.Evidence(exercise, exercise.relpath(root), "0" * 64, {}, [1, 2],
                                   items)


@pytest.fixture
def quick_repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setattr(promote_module, "gather_evidence", passing_evidence)
    return make_repo(tmp_path)


@pytest.mark.child
def test_a_quick_promotion_moves_records_and_commits(quick_repo: Path) -> None:
    repo = quick_repo
    before = git(repo, "rev-parse", "HEAD").strip()
    # someone's unrelated staged work must stay staged and out of the promotion's commit
    (repo / "README.md").write_text((repo / "README.md").read_text() + "\nstaged by someone\n")
    git(repo, "add", "README.md")
    assert promote_module.promote("ex3", repo, say=lambda _: None) == 0
    assert (repo / "exercises/promoted" / FILES["ex3"]).is_file()
    assert git(repo, "rev-parse", "HEAD~1").strip() == before
    assert "README.md" not in git(repo, "show", "--name-only", "--format=", "HEAD")
    assert git(repo, "status", "--porcelain") == "M  README.md\n"


@pytest.mark.child
@pytest.mark.parametrize("step", ["journal", "moved", "recorded", "checked", "commit"])
def test_an_interrupted_promotion_leaves_no_half_state(quick_repo: Path, step: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    repo = quick_repo
    source = repo / "exercises" / "suggested" / FILES["ex3"]
    source.write_text(source.read_text() + "\n# an instructor's unstaged edit\n")
    before = snapshot(repo)

    def interrupt(name: str) -> None:
        if name == step:
            raise KeyboardInterrupt
    monkeypatch.setattr(transaction, "_checkpoint", interrupt)
    with pytest.raises(KeyboardInterrupt):
        promote_module.promote("ex3", repo, say=lambda _: None)
    assert snapshot(repo) == before
    assert not (repo / promote_module.JOURNAL).exists()


def test_a_failing_page_check_on_the_staged_tree_puts_everything_back(
        quick_repo: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    repo = quick_repo
    before = snapshot(repo)
    seen = []

    def failing_page(tree, exercise_id, rel, status, number=6):
        seen.append((tree, (tree / rel).is_file()))
        return evidence.Item(number, "page", "page", ["broken"], ["fix it"])
    monkeypatch.setattr(promote_module, "page_item", failing_page)
    lines = []
    assert promote_module.promote("ex3", repo, say=lines.append) == 1
    assert seen == [(repo, True)]  # it ran on the real, staged tree
    assert "Not promoted: the page check failed on the staged tree" in "\n".join(lines)
    assert snapshot(repo) == before


def _script(tmp_path: Path, repo: Path, body: str) -> Path:
    """A promotion in its own process, with the gate replaced by the passing stand-in."""
    script = tmp_path / "run_promotion.py"
    script.write_text(textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(repo)!r})
        from graders import cli
        from graders.authoring import evidence, promote, transaction

        def passing_evidence(exercise, root, seeds=None):
            items = [evidence.Item(n, key, key) for n, key in enumerate(
                ("stub_and_solution", "kill_matrix", "stable", "metadata", "time_budget"), 1)]
            return evidence.Evidence(exercise, exercise.relpath(root), "0" * 64, {{}}, [1, 2],
                                    items)
        promote.gather_evidence = passing_evidence
    """) + textwrap.dedent(body))
    return script


def test_ctrl_c_while_the_staged_tree_is_checked(tmp_path: Path) -> None:
    repo = make_repo(tmp_path)
    before = snapshot(repo)
    script = _script(tmp_path, repo, f"""
        def slow_page(tree, exercise_id, rel, status, number=6):
            transaction.run_interruptibly(["sleep", "60"], cwd=tree, timeout=120)
        promote.page_item = slow_page
        sys.exit(cli.main(["--root", {str(repo)!r}, "promote", "ex3"]))
    """)
    proc = subprocess.Popen([PY, str(script)], cwd=repo, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    staged = repo / "exercises" / "promoted" / FILES["ex3"]
    deadline = time.monotonic() + 60
    while not staged.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert staged.exists(), proc.communicate()
    time.sleep(0.3)  # inside the (slow) page check now
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "interrupted" in err, out + err
    assert snapshot(repo) == before


@pytest.mark.child
def test_a_killed_promotion_is_put_back_by_the_next_run(tmp_path: Path) -> None:
    repo = make_repo(tmp_path)
    before = snapshot(repo)
    script = _script(tmp_path, repo, f"""
        def die(step):
            if step == "recorded":
                os.kill(os.getpid(), signal.SIGKILL)
        transaction._checkpoint = die
        promote.promote("ex3", {str(repo)!r})
    """)
    done = subprocess.run([PY, str(script)], cwd=repo, env=ENV, capture_output=True, text=True)
    assert done.returncode == -signal.SIGKILL
    assert (repo / promote_module.JOURNAL).exists()  # half moved, with its journal
    assert (repo / "exercises" / "promoted" / FILES["ex3"]).exists()
    dry = cli(repo, "promote", "ex3", "--dry-run")
    assert dry.returncode == 2 and "cut short" in dry.stderr
    lines = []
    promote_module.recover(repo, lines.append)
    assert "was interrupted" in lines[0]
    assert snapshot(repo) == before


# ---- a generator draft's record, as the gate finds it ------------------------------------------
def test_the_gate_finds_a_drafts_record_beside_it_and_refuses_one_inside_the_file(tmp_path):
    """Item 4 shows where the record lives and what the draft overlaps, and the evidence
    identity covers it; a DRAFT literal left in the exercise file (learners get that file
    once it is promoted) fails the item, with what to do."""
    from graders.authoring.draft.record import write_record
    from graders.metadata import read_exercise
    suggested = tmp_path / "exercises" / "suggested"
    suggested.mkdir(parents=True)
    path = suggested / "ex5_bughunt_x.py"
    path.write_text('EXERCISE = {"id": "ex5", "title": "t", "kind": "bughunt", "points": 1, '
                    '"prompt": "p", "hint": "h",\n            "function": "reverse_posterior_'
                    'mean", "grader": "graders.properties.reverse_step"}\nPROMOTION = None\n')
    record = {"generator": "draft bughunt 1", "kind": "bughunt",
              "mutation": {"operator": "flip_sign"}, "measurements": {"rank": 1},
              "overlaps": [{"exercise": "ex4", "function": "reverse_posterior_mean"}]}
    write_record(tmp_path, "ex5", path.name, record)
    item = evidence.Item(4, "metadata", "metadata")
    evidence.metadata(read_exercise(path, "suggested", tmp_path), item)
    assert item.ok, item.lines()
    shown = "\n".join(item.lines())
    assert "its record (what was changed and what qualified it): exercises/drafts/ex5.json" \
        in shown
    assert "overlaps ex4: it already grades this function as reverse_posterior_mean" in shown
    assert "draft_record" in evidence.identity(tmp_path, "ex5")

    path.write_text(path.read_text() + "DRAFT = " + repr(record) + "\n")
    item = evidence.Item(4, "metadata", "metadata")
    evidence.metadata(read_exercise(path, "suggested", tmp_path), item)
    assert not item.ok
    assert item.fixes == ['move the literal\'s value, as JSON with "exercise" and "file" added, '
                          "to exercises/drafts/ex5.json (where the generator now writes it) and "
                          "delete it from the exercise file"]
    assert "holds a DRAFT literal" in "\n".join(item.lines())
