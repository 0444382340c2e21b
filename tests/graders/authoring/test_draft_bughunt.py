"""`python -m graders draft bughunt`: mutants of the reference, measured in the evaluator.

The mutation operators and rewrites are checked on the reference's own text (no evaluator);
the agreement grader on time_embedding's reference and mutants; the generator end to end in a
scratch repository, narrowed to q_sample (one generator run shared by the tests below: it
trains the ring toy about ten times), then one drafted candidate promoted for real, through
the gate, in that scratch repository."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from graders.authoring.draft.mutate import mutants
from graders.authoring.draft.region import RegionNotFound, region_functions
from graders.authoring.draft.rewrites import replace_docstring, rewrites
from graders.metadata import find_exercises, read_exercise
from graders.metadata.files import code_fingerprint, read_literal, read_literals
from tests import ROOT
from tests.graders.authoring.test_promote import ENV, git, make_repo, promote_and_check

pytestmark = [pytest.mark.child, pytest.mark.training]  # make quick leaves them out

PY = sys.executable


def _core() -> dict:
    return {fn.name: fn for fn in region_functions("core")}


# ---- mutants and rewrites, on the reference's own text -------------------------------------
def test_the_core_region_has_its_functions_in_file_order() -> None:
    assert list(_core()) == ["time_embedding", "make_schedule", "q_sample", "posterior_mean",
                             "diffusion_loss", "p_sample_loop"]
    with pytest.raises(RegionNotFound, match="no region 'nope'.*setup, core, toy"):
        region_functions("nope")


def test_q_sample_mutants_include_ex3s_bug_in_the_reference_layout() -> None:
    found = {(m.mutation.operator, m.mutation.after): m for m in
             mutants(_core()["q_sample"], "forward_noise")}
    bug = found[("drop_sqrt", "1 - acp")]
    # the very line ex3 ships: the reference's layout, renamed, parenthesised only as needed
    assert "    return acp ** 0.5 * x0 + (1 - acp) * noise\n" in bug.source
    assert "def forward_noise(x0: torch.Tensor, noise: torch.Tensor, acp)" in bug.source
    assert ("flip_sign", "acp ** 0.5 * x0 - (1 - acp) ** 0.5 * noise") in found
    assert ("one_minus", "acp") in found
    for mutant in found.values():
        tree = ast.parse(mutant.source)
        assert [n.name for n in tree.body if isinstance(n, ast.FunctionDef)] == ["forward_noise"]
        assert mutant.source.startswith("from __future__ import annotations\n")


def test_only_arguments_of_one_kind_are_swapped() -> None:
    kinds = {"x_t": "data", "x0": "data", "beta_t": "s", "acp_t": "s", "acp_prev": "s"}
    found = mutants(_core()["posterior_mean"], "reverse_posterior_mean",
                    swappable=lambda a, b: kinds[a] == kinds[b])
    swaps = sorted(m.mutation.before for m in found if m.mutation.operator == "swap_names")
    assert swaps == ["acp_t and acp_prev", "beta_t and acp_prev", "beta_t and acp_t",
                     "x_t and x0"]


def test_index_shifts_and_dropped_clamps_are_found_where_the_code_has_them() -> None:
    ops = {(m.mutation.operator, m.mutation.after) for m in
           mutants(_core()["p_sample_loop"], "p_sample_loop")}
    assert ("shift_index", "acp[t - 1]") in ops and ("shift_index", "sigma[t + 1]") in ops
    schedule = {(m.mutation.operator, m.mutation.before) for m in
                mutants(_core()["make_schedule"], "make_schedule")}
    assert ("drop_clamp", "var.clamp(min=1e-20)") in schedule


def test_rewrites_keep_the_meaning_and_parse() -> None:
    import torch

    import reference.diffusion as rd
    fn = _core()["q_sample"]
    found = {r.name: r for r in rewrites(fn, "forward_noise")}
    assert set(found) == {"correct_tensor_sqrt", "correct_commuted", "correct_float64_inside"}
    x0, noise = torch.randn(4, 2), torch.randn(4, 2)
    acp = torch.rand(4, 1)
    want = rd.q_sample(x0, noise, acp)
    for rewrite in found.values():  # the reference's own rewrites: trusted, run here
        space: dict = {}
        exec(compile(rewrite.source, rewrite.name, "exec"), space)
        got = space["forward_noise"](x0, noise, acp)
        assert got.dtype == want.dtype and torch.allclose(got, want, atol=1e-6), rewrite.name


def test_a_stub_docstring_is_replaced_without_touching_the_code() -> None:
    bug = next(m for m in mutants(_core()["q_sample"], "forward_noise")
               if m.mutation.after == "1 - acp")
    stub = replace_docstring(bug.source, "forward_noise", "One expression is changed.")
    assert "sqrt(1 - acp) noise" not in stub and '"""One expression is changed."""' in stub
    assert stub.splitlines()[-1] == bug.source.splitlines()[-1]


# ---- the agreement grader --------------------------------------------------------------------
def test_the_agreement_grader_passes_the_reference_and_kills_a_mutant(tmp_path: Path) -> None:
    from graders.authoring.draft.measure import grading_exercise, targets
    from graders.grading import Job, grade_files
    found = {t.name: t for t in targets("core", ROOT)[0]}
    target = found["time_embedding"]
    assert target.grader == {"kind": "agreement", "reference": "time_embedding",
                             "region": "core"}
    fn = _core()["time_embedding"]
    files = {"correct": next(r for r in rewrites(fn, "time_embedding")
                             if r.name == "correct_float64_inside").source,
             "wrong": next(m for m in mutants(fn, "time_embedding")
                           if m.mutation.operator == "flip_sign").source}
    paths = []
    for name, source in files.items():
        paths.append(tmp_path / f"{name}.py")
        paths[-1].write_text(source)
    exercise = grading_exercise(target, "ex90", ROOT)
    correct, wrong = grade_files([Job(exercise, p, p.name) for p in paths])
    assert correct.state == "passing", correct.report()
    assert wrong.state == "failing"
    assert "agrees_on_real_inputs" in wrong.extra_data["failed_checks"]
    assert "returns_tensor" not in wrong.extra_data["failed_checks"]  # silent: shapes kept
    assert "T = 2 steps" in wrong.report()  # the message names the real use it failed on
    # what the draft would ask a person to add: laws that hold for the reference
    from graders.properties.agreement import suggestions
    laws = {law.key: law.text for law in suggestions("time_embedding")}
    assert set(laws) == {"bounded", "rowwise"} and "[-1, 1]" in laws["bounded"]


def test_a_mutant_that_hangs_costs_one_time_limit(tmp_path: Path) -> None:
    from graders.authoring.draft.measure import each_in_evaluators
    files = {"hangs": "def forward_noise(x0, noise, acp):\n    while True:\n        pass\n",
             "fine": "def forward_noise(x0, noise, acp):\n    return x0 + noise\n"}
    paths = []
    for name, text in files.items():
        paths.append(tmp_path / f"{name}.py")
        paths[-1].write_text(text)
    seen: dict[str, str] = {}

    def work(path: Path, evaluator) -> None:
        import torch
        fn = evaluator.load(path.name, "forward_noise", ("x0", "noise", "acp"),
                            display=path.name, call_limit=1.0)
        seen[path.stem] = str(fn(torch.ones(1), torch.ones(1), 0.5).tolist())

    each_in_evaluators(paths, lambda p: p, work,
                        lambda p, why: seen.__setitem__(p.stem, f"stopped: {why}"))
    assert seen["hangs"].startswith("stopped:") and "did not return within 1 s" in seen["hangs"]
    assert seen["fine"] == "[2.0]"  # graded afterwards, in a fresh evaluator


# ---- which functions the exercises grade, and the preference for the others --------------
def test_the_graded_functions_come_from_the_exercises_metadata(tmp_path: Path) -> None:
    """ex3 and ex4 name the reference function they stand for; an exercise added by hand
    (here one of time_embedding, with an agreement grader) counts without any list to edit."""
    from graders.authoring.draft.record import graded_functions
    assert graded_functions(ROOT) == {
        "q_sample": [{"exercise": "ex3", "function": "forward_noise"}],
        "posterior_mean": [{"exercise": "ex4", "function": "reverse_posterior_mean"}]}
    suggested = tmp_path / "exercises" / "suggested"
    suggested.mkdir(parents=True)
    for exercise in find_exercises(ROOT):
        (suggested / exercise.path.name).write_bytes(exercise.path.read_bytes())
    (suggested / "ex9_bughunt_time.py").write_text(
        'EXERCISE = {"id": "ex9", "title": "t", "kind": "bughunt", "points": 1, "prompt": "p",\n'
        '            "hint": "h", "function": "time_embedding", "grader": {"kind": "agreement",'
        ' "reference": "time_embedding", "region": "core"}}\n')
    found = graded_functions(tmp_path)
    assert found["time_embedding"] == [{"exercise": "ex9", "function": "time_embedding"}]
    assert found["posterior_mean"] == [{"exercise": "ex4", "function": "reverse_posterior_mean"}]


def _record(name: str, graded: str, value: float, overlaps: list[dict], tmp_path: Path):
    """A measured mutant of the reference's `name` whose teaching value is `value` (its
    ring_hit lost at every seed; the grader names no misconception: weight 0.75 or 0.5)."""
    from graders.authoring.draft.measure import Record, Target
    fn = _core()[name]
    kind = {"kind": "agreement", "reference": name, "region": "core"}
    mutant = mutants(fn, graded)[0]
    record = Record(mutant, Target(fn, graded, kind, fn.params, name, overlaps),
                    tmp_path / f"{name}.py")
    record.kill = {"state": "failing", "failed": ["agrees_with_reference"], "misconceptions": []}
    record.toy = {seed: {"reference": {"ring_hit": 0.96},
                         "mutant": {"ring_hit": 0.96 - value / 0.5, "loss_first": 1.0,
                                    "loss_last": 0.4}} for seed in (0, 1, 2)}
    return record


def test_a_function_no_exercise_grades_ranks_before_a_graded_one(tmp_path: Path) -> None:
    """ex4 asks learners to write posterior_mean: a draft of it ranks after one of
    time_embedding, even one teaching less, and the table says what it overlaps."""
    from graders.authoring.draft.bughunt import overlap_notes, table
    from graders.authoring.draft.measure import Outcome, rank
    ex4 = [{"exercise": "ex4", "function": "reverse_posterior_mean"}]
    graded = _record("posterior_mean", "reverse_posterior_mean", 0.4, ex4, tmp_path)
    fresh = _record("time_embedding", "time_embedding", 0.1, [], tmp_path)
    assert graded.teaching_value() > fresh.teaching_value()
    assert rank([graded, fresh]) == [fresh, graded]
    outcome = Outcome("core", [graded, fresh], {}, {}, rank([graded, fresh]), 1.0,
                      ROOT / "reference" / "diffusion.py")
    ids = {graded.key: "ex6", fresh.key: "ex5"}
    shown = table(outcome, ids)
    assert "overlaps ex4, which already grades it as reverse_posterior_mean" in shown
    assert shown.index("time_embedding") < shown.index("overlaps ex4")
    assert overlap_notes(outcome, outcome.ranked, ids) == [
        "Note: ex6 overlaps ex4, which already grades it as reverse_posterior_mean (only 1 "
        "candidate(s) of functions no exercise grades qualified, each drafted first)."]
    assert overlap_notes(outcome, outcome.ranked[:1], ids) == []


# ---- the generator, end to end in a scratch repository ----------------------------------------
def _draft(repo: Path, *args: str, functions: tuple[str, ...] | None = None
           ) -> subprocess.CompletedProcess:
    """The CLI verb in the scratch repository, optionally narrowed to some functions (not a
    command-line option: through the same entry point, with the narrowing added)."""
    code = ("import sys\nfrom graders.cli import build_parser\n"
            "from graders.authoring.draft.bughunt import draft_bughunt\n"
            "args = build_parser().parse_args(['draft', 'bughunt', *sys.argv[1:]])\n"
            f"args.functions = {functions!r}\n"
            "sys.exit(draft_bughunt(args))\n")
    return subprocess.run([PY, "-c", code, *args], cwd=repo, env=ENV, capture_output=True,
                          text=True, timeout=1200)


@pytest.fixture(scope="module")
def drafted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    repo = make_repo(tmp_path_factory.mktemp("draft"))
    done = _draft(repo, "--max", "2", functions=("q_sample",))
    return repo, done


def test_bad_usage_is_one_line_and_exit_2(tmp_path: Path) -> None:
    done = subprocess.run([PY, "-m", "graders", "draft", "bughunt", "--region", "nope",
                           "--dry-run"], cwd=ROOT, env=ENV, capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("error: no region 'nope'")
    assert "Traceback" not in done.stderr
    done = subprocess.run([PY, "-m", "graders", "draft", "bughunt", "--max", "0"], cwd=ROOT,
                          env=ENV, capture_output=True, text=True)
    assert done.returncode == 2 and "--max must be at least 1" in done.stderr


def test_the_generator_drafts_ranked_measured_candidates(drafted) -> None:
    repo, done = drafted
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    # ex3's own bug is found, and reported as its duplicate rather than written
    assert "drop_sqrt `1 - acp`" in out and "duplicate of ex3" in out
    assert "Wrote: ex5 (exercises/suggested/ex5_bughunt_q_sample_" in out
    # q_sample is ex3's function: said in the table, the summary and each record
    assert "overlaps ex3, which already grades it as forward_noise (ranked after" in out
    assert ("Note: ex5 overlaps ex3, which already grades it as forward_noise (no candidate of "
            "a function no exercise grades qualified).") in out
    files = sorted((repo / "exercises" / "suggested").glob("ex[56]_bughunt_q_sample_*.py"))
    assert len(files) == 2
    for rank, path in enumerate(files, start=1):
        exercise = read_exercise(path, "suggested", repo)
        assert exercise.kind == "bughunt" and exercise.function == "forward_noise"
        assert exercise.meta["reference"] == "q_sample"
        assert exercise.stub == code_fingerprint(path.read_text(), ["WHY_LOSS_FALLS"])
        draft = exercise.draft   # read from its record, exercises/drafts/exN.json
        assert (repo / "exercises" / "drafts" / f"{exercise.id}.json").is_file()
        assert draft["kind"] == "bughunt" and draft["mutation"]["function"] == "q_sample"
        assert draft["grader"]["kind"] == "property"
        assert draft["overlaps"] == [{"exercise": "ex3", "function": "forward_noise"}]
        # The exercise file learners get names neither the correct expression nor the change.
        mutation, text = draft["mutation"], path.read_text()
        assert "DRAFT" not in read_literals(path, ["DRAFT"])
        assert f"`{mutation['before']}` -> `{mutation['after']}`" not in text
        assert mutation["before"] not in text.split("def forward_noise")[1]
        m = draft["measurements"]
        assert m["rank"] == rank and m["seeds"] == [0, 1, 2]
        for seed in ("0", "1", "2"):  # silent and consequential, as measured, at every seed
            ref, mine = m["toy"][seed]["reference"], m["toy"][seed]["mutant"]
            assert mine["loss_last"] <= 0.9 * mine["loss_first"]
            assert ref["ring_hit"] - mine["ring_hit"] >= 0.1 or \
                mine["radius_error"] >= 2 * ref["radius_error"] or \
                mine["modes_covered"] < ref["modes_covered"]
        assert m["kill"]["state"] == "failing" and m["kill"]["failed"]
        # the stub does not state the formula it breaks
        assert "sqrt(1 - acp)" not in path.read_text().split("def forward_noise")[1]
        variants = repo / "exercises" / "solutions" / exercise.id
        kinds = [read_literal(p, "VARIANT")["kind"] for p in variants.glob("*.py")]
        assert kinds.count("solution") == 1 and kinds.count("correct") >= 1
        assert kinds.count("wrong") >= 3
    first = read_exercise(files[0], "suggested", repo).draft["measurements"]["teaching_value"]
    second = read_exercise(files[1], "suggested", repo).draft["measurements"]["teaching_value"]
    assert first >= second


def test_a_drafted_candidate_passes_the_gate_and_is_promoted(drafted) -> None:
    repo, done = drafted
    assert done.returncode == 0, done.stderr
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", "scratch: the drafted candidates")
    # The code exercises' gate end to end (test_promote.py does a predict exercise's).
    name = next((repo / "exercises" / "suggested").glob("ex5_bughunt_q_sample_*.py")).name
    gate = promote_and_check(repo, "ex5", name)
    assert "shipped stub: not attempted, 0/6 (ci profile)" in gate, gate
    # The gate found the record where it lives and said what the draft overlaps; promotion
    # left the record there, and the promoted file still holds none of it.
    assert "its record (what was changed and what qualified it): exercises/drafts/ex5.json" \
        in gate, gate
    assert "overlaps ex3: it already grades this function as forward_noise" in gate, gate
    promoted = repo / "exercises" / "promoted" / name
    assert "DRAFT" not in read_literals(promoted, ["DRAFT"])
    assert read_exercise(promoted, "promoted", repo).draft["mutation"]["function"] == "q_sample"


def test_a_drafted_stub_left_as_shipped_is_not_attempted(drafted, tmp_path: Path) -> None:
    """Its bug lets some checks pass, yet the file as shipped (re-commented, or with only its
    written answer filled in) earns nothing: its code is EXERCISE["stub"]. Any change to the
    code is graded, even one that leaves the bug in place."""
    import dataclasses

    from graders.grading import Job, grade_files
    repo, done = drafted
    assert done.returncode == 0, done.stderr
    path = next((repo / "exercises" / "suggested").glob("ex6_bughunt_q_sample_*.py"))
    exercise = read_exercise(path, "suggested", repo)
    text = path.read_text()
    edits = {
        "recommented": text.replace("def forward_noise(", "# I looked.\ndef forward_noise(")
        .replace("with one change (see the prompt).", "Still buggy."),
        "answered": text.replace('WHY_LOSS_FALLS = ""', 'WHY_LOSS_FALLS = "It still fits."'),
        "rebound": text + "\n\nforward_noise = forward_noise\n",  # code changed, bug kept
    }
    for name, edited in edits.items():
        assert edited != text, name
        (tmp_path / f"{name}.py").write_text(edited)
    variants = repo / "exercises" / "solutions" / exercise.id
    wrong = next(p for p in sorted(variants.glob("wrong_*.py")))
    files = [path, *(tmp_path / f"{name}.py" for name in edits), wrong, variants / "solution.py"]
    shipped, recommented, answered, rebound, other_bug, fixed = grade_files(
        [Job(exercise, p, p.name) for p in files])
    for result in (shipped, recommented, answered):
        assert result.state == "not_attempted" and result.score == 0, result.report()
        assert "still the code you were given" in result.report()
        assert result.extra_data["untouched"] is True
    assert rebound.state == "failing" and 0 < rebound.score < exercise.points, rebound.report()
    assert other_bug.state == "failing", other_bug.report()
    assert fixed.state == "passing", fixed.report()
    # Without the fingerprint, the stub itself earns that partial credit: what "stub" stops.
    unmarked = dataclasses.replace(exercise, meta={k: v for k, v in exercise.meta.items()
                                                   if k != "stub"})
    [partial] = grade_files([Job(unmarked, path, path.name)])
    assert partial.state == "failing" and 0 < partial.score < exercise.points, partial.report()


def test_the_gate_refuses_a_drafted_stub_edited_after_its_fingerprint(drafted, tmp_path) -> None:
    """An instructor who changes a drafted stub's code before promoting it must renew
    EXERCISE["stub"]: the gate's metadata item says so and gives the new value."""
    from graders.authoring.evidence_code import _stub_defines
    repo, done = drafted
    assert done.returncode == 0, done.stderr
    path = next((repo / "exercises" / "suggested").glob("ex6_bughunt_q_sample_*.py"))
    params = ("x0", "noise", "acp")
    assert _stub_defines(read_exercise(path, "suggested", repo), params) == []
    edited = tmp_path / path.name
    edited.write_text(path.read_text().replace("def forward_noise(", "SCALE = 1\n\n\n"
                                                "def forward_noise("))
    problems = _stub_defines(read_exercise(edited, "suggested", repo), params)
    want = code_fingerprint(edited.read_text(), ["WHY_LOSS_FALLS"])
    assert problems == [f"EXERCISE['stub'] is not this file's code fingerprint: the stub's "
                        f"code changed after it was taken; set it to {want!r}"]
