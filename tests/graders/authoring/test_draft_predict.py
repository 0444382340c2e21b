"""`python -m graders draft predict`: the decision rule and the candidate file on synthetic
measurements (no runs), then once end to end in a scratch clone of the repository: one knob
swept at seeds 0-4 (a dry run, then the real one reusing its runs), the candidate promoted by
the real gate and commit, re-drafting it reported as a duplicate, and few_steps reported as a
duplicate of ex2."""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

import pytest

from graders.authoring.draft import sweep, sweep_candidate, sweep_duplicates, sweep_effects
from graders.authoring.draft.knobs import KNOBS, METRICS
from graders.authoring.draft.record import write_record
from graders.authoring.predict_claims import explanation, intended_choices
from graders.authoring.release import leaks, release_content, secrets_of
from graders.metadata import read_exercise
from graders.metadata.files import read_literals
from graders.predict.exercise import load_exercise
from tests import ROOT
from tests.graders.authoring.test_promote import ENV, PY, _consistent_chapter, git

pytestmark = [pytest.mark.child, pytest.mark.training]  # make quick leaves them out

RING = "toy_diffusion_ring_hit"
BASE_RING = [0.965, 0.948, 0.98, 0.967, 0.963]


def effect(changed: list[float], knob: str = "narrow", base: list[float] = BASE_RING,
           metric: str = RING) -> sweep_effects.Effect:
    return sweep_effects.Effect(KNOBS[knob], METRICS[metric], list(base), list(changed))


def runs_of(effect_: sweep_effects.Effect) -> dict[str, list[dict]]:
    """Synthetic metrics files holding the effect's numbers (the rest at base values)."""
    filler = {"toy_diffusion_mean_radius": 0.98, "toy_diffusion_modes_covered": 8,
              "toy_regress_mean_radius": 0.04, "toy_regress_ring_hit": 0.0,
              "toy_regress_modes_covered": 0, "toy_final_loss": 0.32, RING: 0.96}
    key = effect_.metric.key
    return {sweep_effects.BASE: [{**filler, key: v} for v in effect_.base],
            effect_.knob.name: [{**filler, key: v} for v in effect_.changed]}


# ---- the decision rule -----------------------------------------------------------------------
def test_a_large_steady_effect_qualifies_with_the_threshold_between_noise_and_effect():
    e = effect([0.40, 0.35, 0.56, 0.35, 0.36])
    assert e.sign == -1 and e.qualifies
    assert e.band == pytest.approx(max(0.05, 3 * 2 ** 0.5 * 0.01157), rel=0.02)
    assert e.no_change_limit >= e.band
    assert e.no_change_limit < e.threshold <= e.smallest


@pytest.mark.parametrize(("changed", "why"), [
    (BASE_RING, "no change at any seed"),
    ([0.97, 0.93, 0.99, 0.95, 0.97], "the direction differs between seeds"),
    ([0.93, 0.92, 0.95, 0.94, 0.93], "too small"),
    ([0.90, 0.30, 0.30, 0.30, 0.30], "too small"),           # one seed barely moved
])
def test_what_does_not_qualify_says_why(changed, why):
    e = effect(changed)
    assert not e.qualifies and e.why_not().startswith(why)


def test_an_effect_that_varies_widely_between_seeds_is_too_unsteady():
    # Every seed falls by more than 1.5 bands, but the fall varies so much that another seed
    # could land short of the threshold.
    e = effect([0.80, 0.10, 0.85, 0.05, 0.82])
    assert e.sign == -1 and e.margin >= sweep_effects.MARGIN
    assert not e.qualifies and e.why_not().startswith("too unsteady")


# ---- the candidate file ----------------------------------------------------------------------
def _write(tmp_path: Path, e: sweep_effects.Effect, exercise_id: str = "ex9") -> tuple[Path, str]:
    name, source, intended = sweep_candidate.candidate_source(exercise_id, e)
    path = tmp_path / "exercises" / "suggested" / name
    path.parent.mkdir(parents=True)
    path.write_text(source, encoding="utf-8")
    return path, intended


def test_a_candidate_file_is_a_sound_predict_exercise_with_its_draft(tmp_path):
    e = effect([0.40, 0.35, 0.56, 0.35, 0.36])
    path, intended = _write(tmp_path, e)
    # What qualified it (its measured direction is the answer) is not in the file a learner
    # gets; it is the record beside it, for the instructor.
    source = path.read_text()
    assert "DRAFT" not in read_literals(path, ["DRAFT"]) and "direction" not in source
    assert e.summary() not in source and "falls at every one of seeds" not in source
    assert read_exercise(path, "suggested", tmp_path).draft is None
    write_record(tmp_path, "ex9", path.name, sweep_candidate.draft_record(e, []))
    found = read_exercise(path, "suggested", tmp_path)     # metadata and record validated
    assert found.draft["kind"] == "predict" and found.draft["knob"]["name"] == "narrow"
    assert found.draft["measurements"]["direction"] == "falls"
    assert found.draft["measurements"]["change"] == [round(c - b, 6) for b, c in
                                                     zip(e.base, e.changed, strict=True)]
    ex = load_exercise(path)
    assert intended_choices(ex) == [intended]
    text = explanation(ex, intended)
    assert text and "0.965 -> 0.4" in text and "16 units are too few" in text
    mech = e.knob.asks[RING]
    texts = " ".join(ex.choices.values())
    assert all(m in texts for m in (mech.falls, mech.rises, mech.none))
    assert sweep_candidate.authoring_problems(path, runs_of(e), e.knob, intended) == []
    # Letters are shuffled per candidate, deterministically: same inputs, same bytes.
    assert sweep_candidate.candidate_source("ex9", e) == sweep_candidate.candidate_source("ex9", e)
    assert subprocess.run([str(ROOT / ".venv/bin/ruff"), "check", "--no-cache", str(path)],
                          capture_output=True).returncode == 0


def test_the_authoring_check_fails_a_candidate_that_one_seed_contradicts(tmp_path):
    e = effect([0.40, 0.35, 0.56, 0.35, 0.36])
    path, intended = _write(tmp_path, e)
    contradicted = effect([0.40, 0.35, 0.56, 0.35, 0.90])  # seed 4 lands in the gap
    problems = sweep_candidate.authoring_problems(path, runs_of(contradicted), e.knob, intended)
    assert problems == ["seed 4: holding [], not [" + intended + "]"]


def test_a_knob_reproducing_ex2_is_its_duplicate_and_a_milder_one_is_not():
    strong = effect([0.40, 0.59, 0.40, 0.51, 0.51], knob="few_steps")
    assert sweep_duplicates.duplicate_of(strong.knob, runs_of(strong), ROOT) == "ex2"
    # Same knob direction (fewer steps), but ex2's intended outcome does not hold on it.
    mild = effect([0.91, 0.90, 0.92, 0.90, 0.93], knob="fewer_steps")
    assert sweep_duplicates.duplicate_of(mild.knob, runs_of(mild), ROOT) is None
    # Another knob altogether, however strong.
    narrow = effect([0.40, 0.35, 0.56, 0.35, 0.36])
    assert sweep_duplicates.duplicate_of(narrow.knob, runs_of(narrow), ROOT) is None


def test_a_knob_turning_a_key_an_exercise_turns_is_said_to_overlap_it():
    """ex2 compares 50 denoising steps with 2: ten or two hundred steps overlap it (and a
    record says so); the width, and another `--break` mode, do not."""
    ex2 = [{"exercise": "ex2", "key": "denoising_steps"}]
    assert sweep_duplicates.overlaps_of(KNOBS["fewer_steps"], ROOT) == ex2
    assert sweep_duplicates.overlaps_of(KNOBS["more_steps"], ROOT) == ex2
    assert sweep_duplicates.overlaps_of(KNOBS["narrow"], ROOT) == []
    assert sweep_duplicates.overlaps_of(KNOBS["wrong_schedule"], ROOT) == []
    fewer = effect([0.91, 0.90, 0.92, 0.90, 0.93], knob="fewer_steps")
    record = sweep_candidate.draft_record(fewer, ex2)
    assert record["overlaps"] == ex2
    assert record["overlap_note"] == "overlaps ex2, which also turns denoising_steps"
    row = sweep.Row(KNOBS["fewer_steps"], None, effect([0.5] * 5, knob="fewer_steps"),
                    "candidate", 1, ex2)
    assert sweep.table([row]).splitlines()[1].endswith(
        "candidate (overlaps ex2, which also turns denoising_steps)")


def test_an_unknown_knob_is_one_line_and_exit_2(capsys):
    args = argparse.Namespace(knob="width", dry_run=True, root=ROOT)
    assert sweep.draft_predict(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no knob 'width'; the knobs are: few_steps, wrong_schedule")


# ---- end to end in a scratch clone -----------------------------------------------------------
def cli(repo: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "graders", *args], cwd=repo, env=ENV, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def drafted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess,
                                                              subprocess.CompletedProcess]:
    """A scratch clone with the working tree's code; `draft predict --knob narrow --dry-run`,
    then the real one (which reuses the dry run's reference runs)."""
    repo = tmp_path_factory.mktemp("draft") / "repo"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(repo)], env=ENV, check=True)
    for folder in ("graders", "exercises", "site_render"):
        shutil.rmtree(repo / folder)
        shutil.copytree(ROOT / folder, repo / folder,
                        ignore=shutil.ignore_patterns("__pycache__", ".promotion-journal.json*"))
    for stray in (repo / "exercises").glob("*/ex*_predict_*.py"):  # nothing drafted before
        if read_exercise(stray, stray.parent.name, repo).draft is not None:
            stray.unlink()
    _consistent_chapter(repo)
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "--allow-empty", "-m", "scratch: the code under test")
    before = sorted(p.name for p in (repo / "exercises").rglob("*.py"))
    dry = cli(repo, "draft", "predict", "--knob", "narrow", "--dry-run")
    assert sorted(p.name for p in (repo / "exercises").rglob("*.py")) == before
    real = cli(repo, "draft", "predict", "--knob", "narrow")
    return repo, dry, real


def test_the_dry_run_prints_the_ranked_table_and_writes_nothing(drafted):
    _, dry, _ = drafted
    assert dry.returncode == 0, dry.stderr
    header, row = dry.stdout.splitlines()[1:3]
    assert header.split()[:4] == ["rank", "knob", "flag", "metric"]
    assert row.split()[:5] == ["1", "narrow", "--model_dim", "16", RING]
    assert row.endswith("candidate (dry run: not written)")
    assert "running" in dry.stderr  # it ran the reference: 5 seeds, base and narrow


def test_the_candidate_is_written_with_the_smallest_free_id_from_reused_runs(drafted):
    repo, _, real = drafted
    assert real.returncode == 0, real.stderr
    assert "running" not in real.stderr  # every run was reused from the dry run
    path = repo / "exercises" / "suggested" / "ex5_predict_narrow.py"
    assert "drafted ex5: exercises/suggested/ex5_predict_narrow.py" in real.stdout
    assert "record (the knob and its measured direction: the answer) is in exercises/drafts/" \
        in real.stdout
    found = read_exercise(path, "suggested", repo)
    m = found.draft["measurements"]
    assert m["metric"] == RING and m["seeds"] == [0, 1, 2, 3, 4] and m["direction"] == "falls"
    assert all(c < -m["threshold"] for c in m["change"])
    assert m["noise_band"] < m["threshold"]
    assert found.draft["overlaps"] == []
    assert "DRAFT" not in read_literals(path, ["DRAFT"]) and m["summary"] not in path.read_text()
    assert git(repo, "status", "--porcelain", "--untracked-files=all") == (
        "?? exercises/drafts/ex5.json\n?? exercises/suggested/ex5_predict_narrow.py\n")


def test_the_candidate_is_promoted_end_to_end_then_redrafting_it_is_a_duplicate(drafted):
    repo, _, _ = drafted
    done = cli(repo, "promote", "ex5", "--seeds", "2")  # the full 5-seed gate: see README
    assert done.returncode == 0, done.stdout + done.stderr
    for n in range(1, 7):
        assert f"[ok]   {n}." in done.stdout, done.stdout
    promoted = repo / "exercises" / "promoted" / "ex5_predict_narrow.py"
    assert promoted.is_file()
    assert "Z2R-Promotion:" in git(repo, "log", "-1", "--format=%B")
    # The gate found the record where it lives; promotion left it there, out of the file.
    assert "its record (what was changed and what qualified it): exercises/drafts/ex5.json" \
        in done.stdout
    assert "DRAFT" not in read_literals(promoted, ["DRAFT"])
    assert read_exercise(promoted, "promoted", repo).draft["measurements"]["direction"] == "falls"
    # The learner release hands the promoted exercise out, and its record stays behind.
    content = release_content(repo)
    assert "exercises/promoted/ex5_predict_narrow.py" in content
    assert not [rel for rel in content if rel.startswith("exercises/drafts/")]
    assert leaks(content, secrets_of(repo), repo) == []
    again = cli(repo, "draft", "predict", "--knob", "narrow")
    assert again.returncode == 1, again.stdout + again.stderr
    assert "duplicate of ex5: not written" in again.stdout
    assert not list((repo / "exercises" / "suggested").glob("ex6_*"))


def test_few_steps_is_reported_as_a_duplicate_of_ex2(drafted):
    repo, _, _ = drafted
    done = cli(repo, "draft", "predict", "--knob", "few_steps")
    assert done.returncode == 1, done.stdout + done.stderr
    (row,) = [line for line in done.stdout.splitlines() if " few_steps " in line]
    assert row.endswith("duplicate of ex2: not written")
