"""Claims as predicates and the numbers inside math: each check fails on the bad input, names
file, line and sentence, and passes on the real chapter (see test_site_page for the copy)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from site_render import claims
from site_render.check import run_checks
from site_render.claims import PredicateError, evaluate, parse_predicate
from site_render.prose import make_markdown
from tests import ROOT
from tests.site_render.test_page import append_prose, edit, make_project, messages


@pytest.fixture
def project(tmp_path: Path) -> Path:
    return make_project(tmp_path)


def prose_line(root: Path, fragment: str) -> int:
    lines = (root / "chapter/chapter.md").read_text().splitlines()
    return next(i for i, line in enumerate(lines, start=1) if fragment in line)


def set_figure(root: Path, name: str, path: str, value) -> None:
    file = root / f"chapter/figures/{name}.json"
    data = json.loads(file.read_text())
    node = data
    keys = path.split(".")
    for key in keys[:-1]:
        node = node[int(key)] if isinstance(node, list) else node[key]
    node[int(keys[-1]) if isinstance(node, list) else keys[-1]] = value
    file.write_text(json.dumps(data))


# ---------------------------------------------------------------- the real chapter
def test_the_real_chapter_passes_every_check():
    assert [str(p) for p in run_checks(ROOT)] == []


def test_every_declared_claim_is_bound_and_holds_on_the_real_figures():
    import tomllib
    meta = tomllib.loads((ROOT / "chapter/chapter.toml").read_text())
    figures = {n: json.loads((ROOT / f"chapter/figures/{n}.json").read_text())
               for n in ("ring", "pusht")}
    assert len(meta["claims"]) >= 10
    for claim_id, spec in meta["claims"].items():
        for text in spec["holds"]:
            assert evaluate(parse_predicate(text), figures) == [], (claim_id, text)
    tokens = make_markdown().parse((ROOT / "chapter/chapter.md").read_text())
    bound = {c for s in claims.sentences(tokens) for c in s.claims}
    assert bound == set(meta["claims"])


# ---------------------------------------------------------------- Done when: a false claim
def test_a_claim_made_false_by_editing_the_figure_data_fails_naming_the_sentence(project):
    # The ring toy at seed 3: the regressor's samples no longer sit at the centre.
    set_figure(project, "ring", "seeds.3.regression.mean_radius", 0.61)
    (msg,) = messages(project)
    line = prose_line(project, "The regressor's samples sit in a tight knot")
    assert msg.startswith(f"chapter/chapter.md:{line}: claim 'regressor_collapses' is false: "
                          "ring.seeds.3.regression.mean_radius < 0.1 is false (0.61 < 0.1)")
    assert "The regressor's samples sit in a tight knot at the centre" in msg


def test_trained_beats_untrained_is_checked_at_every_seed_with_disjoint_intervals(project):
    data = json.loads((project / "chapter/figures/pusht.json").read_text())
    trained_lo = data["seeds"]["2"]["steps_100"]["success_ci95"][0]
    set_figure(project, "pusht", "seeds.2.untrained.success_ci95.1", trained_lo + 0.01)
    (msg,) = messages(project)
    assert "claim 'trained_beats_untrained' is false: pusht.seeds.2.steps_100.success_ci95.0 > " \
           "pusht.seeds.2.untrained.success_ci95.1 is false" in msg
    assert msg.startswith(f"chapter/chapter.md:{prose_line(project, 'The trained policy beats')}:")


def test_the_blob_claim_fails_on_the_issue_measurement(project):
    # What the old page said ("almost none on the ring") would be false: a blob with a
    # ring share above the predicate's bound at one seed fails.
    set_figure(project, "ring", "seeds.1.blob.ring_hit", 0.36)
    (msg,) = messages(project)
    assert "claim 'blob_mostly_off_the_ring' is false: ring.seeds.1.blob.ring_hit < 1 / 3 is " \
        "false (0.36 < 0.333333)" in msg


def test_an_undeclared_claim_an_unbound_claim_and_a_bad_predicate(project):
    line = append_prose(project, "The samples improve a lot.{{claim: no_such_claim}}")
    found = messages(project)
    assert any(m.startswith(f"chapter/chapter.md:{line}: claim 'no_such_claim' is not declared")
               and "'The samples improve a lot.'" in m for m in found), found
    toml = project / "chapter/chapter.toml"
    toml.write_text(toml.read_text() + '\n[claims.orphan]\nholds = ["ring.seeds.*.blob.ring_hit '
                    '< 1"]\n\n[claims.broken]\nholds = ["ring.seeds.*.blob.ring_hit < < 1"]\n'
                    '\n[claims.missing_path]\nholds = ["ring.seeds.*.blobb.ring_hit < 1"]\n')
    append_prose(project, "A bound sentence.{{claim: missing_path}}")
    text = toml.read_text().splitlines()
    orphan = text.index("[claims.orphan]") + 1
    broken = text.index("[claims.broken]") + 1
    found = messages(project)
    assert f"chapter/chapter.toml:{orphan}: claim 'orphan' is bound to no sentence: mark one " \
           "with {{claim: orphan}} or remove the claim" in found
    assert any(m.startswith(f"chapter/chapter.toml:{broken}: claim 'broken': expected a number")
               for m in found), found
    assert any("claim 'missing_path' cannot be evaluated: ring.seeds.0.blobb is not in the figure "
               "data" in m for m in found), found


def test_a_qualitative_sentence_without_a_predicate_fails(project):
    line = append_prose(project, "First line.\nWith two steps the samples collapse onto a blob.")
    (msg,) = messages(project)
    assert msg.startswith(f"chapter/chapter.md:{line + 1}: 'collapse' states a measured outcome, "
                          "but the sentence binds no predicate")


def test_a_marker_binds_the_sentence_it_follows_not_the_next_one():
    tokens = make_markdown().parse("One sentence here.{{claim: a}} Another one. A third "
                                   "{{claim: b}} in the middle.\n")
    found = [(s.text, s.claims) for s in claims.sentences(tokens)]
    assert found == [("One sentence here.", ["a"]), ("Another one.", []),
                     ("A third in the middle.", ["b"])]


# ---------------------------------------------------------------- Done when: numbers in math
@pytest.mark.parametrize("old, new", [
    ("within $0.2$ of the", "within $0.3$ of the"),                   # the tolerance, retyped
    ("capped at $0.999$", "capped at $0.97$"),                        # a decimal
    ("has a\nmean radius of {{ ring.across.blob.mean_radius | range_f2 }}",
     "has a\nmean radius of $0.87$"),                                 # a measurement as math
    ("success with its $95\\%$ interval", "success with its $25\\%$ interval"),
])
def test_a_measured_number_typed_inside_math_fails(project, old, new):
    edit(project / "chapter/chapter.md", old, new)
    found = messages(project)
    number = new.split("$")[1].split("\\")[0]
    line = prose_line(project, new.splitlines()[-1])
    assert any(m.startswith(f"chapter/chapter.md:{line}: '{number}' inside math") and
               "reads as a measurement" in m for m in found), found


def test_a_declared_constant_must_stand_in_its_code(project):
    edit(project / "reference/diffusion.py", "tol: float = 0.2", "tol: float = 0.25")
    found = messages(project)
    constant = [m for m in found if m.startswith("chapter/chapter.toml:")]
    assert len(constant) == 1 and "constant 0.2: 'tol: float = 0.2' is no longer in " \
        "reference/diffusion.py" in constant[0]


def test_math_with_only_constants_and_whole_numbers_passes(project):
    append_prose(project, "Constants $s = 0.008$, $10^{-6}$, $T - 1$ and $\\sigma = 0.7$.")
    assert messages(project) == []


# ---------------------------------------------------------------- step-count words
def test_a_template_pointing_at_another_step_count_than_the_prose_says_fails(project):
    edit(project / "chapter/chapter.md", "{{ ring.across.diffusion.steps_2.ring_hit | range_pct }} "
         "of the two-step samples", "{{ ring.across.diffusion.steps_10.ring_hit | range_pct }} of "
         "the two-step samples")
    found = messages(project)
    assert any("ring.across.diffusion.steps_10.ring_hit is the 10-step figure, but the sentence "
               "speaks of 2 step(s)" in m for m in found), found


# ---------------------------------------------------------------- the predicate language
def test_predicates_move_all_wildcards_together_and_report_each_failing_seed():
    figures = {"f": {"seeds": {"0": {"a": 1, "b": 2}, "1": {"a": 3, "b": 2}, "2": {"a": 5,
                                                                                 "b": 9}}}}
    assert evaluate(parse_predicate("f.seeds.*.a < f.seeds.*.b"), figures) == [
        "f.seeds.1.a < f.seeds.1.b is false (3 < 2)"]
    assert evaluate(parse_predicate("f.seeds.*.a * 2 - 1 <= (f.seeds.*.b + 1) * 3"),
                    figures) == []
    assert evaluate(parse_predicate("f.seeds.0.a == 1"), figures) == []
    assert len(evaluate(parse_predicate("f.seeds.*.a > 10"), figures)) == 3


@pytest.mark.parametrize("text, fragment", [
    ("ring.x <", "expected a number"), ("ring.x 3", "needs one comparison"),
    ("1 < 2 < 3", "one comparison per predicate"), ("ring.x < $", "cannot read"),
    ("(1 < 2", "missing ')'"),
])
def test_malformed_predicates_say_what_is_wrong(text, fragment):
    with pytest.raises(PredicateError, match=re.escape(fragment)):
        parse_predicate(text)


def test_a_path_to_a_non_number_is_an_error_not_a_pass():
    with pytest.raises(PredicateError, match="not a number"):
        evaluate(parse_predicate("f.s < 1"), {"f": {"s": [1, 2]}})


def test_a_link_to_an_anchor_the_page_lacks_fails(project):
    edit(project / "chapter/chapter.md", "[ex2](#exercise-ex2)", "[ex2](#exercise-ex9)")
    line = prose_line(project, "[ex2](#exercise-ex9)")
    assert messages(project) == [f"chapter/chapter.md:{line}: link #exercise-ex9 points at "
                                 "nothing on the page (anchors: headings, exercise-ID for the "
                                 "exercises' ids, code-REGION, colophon)"]
    edit(project / "chapter/chapter.md", "[ex2](#exercise-ex9)", "[ex2](#break-it)")
    assert messages(project) == []


@pytest.mark.parametrize("old, new, fragment", [
    ('text = "tol: float = 0.2"', 'text = "tol: float = 0.3"',
     "constant 0.2: its text 'tol: float = 0.3' does not contain the value"),
    ('source = "reference/figures.py"', 'source = "reference/nowhere.py"',
     "constant 0.7: source reference/nowhere.py not found"),
    ('text = "95 % Wilson score interval"', 'txt = "95 % Wilson score interval"',
     "[[constants]] entry 5: needs value, source"),
])
def test_malformed_constant_declarations_are_reported(project, old, new, fragment):
    edit(project / "chapter/chapter.toml", old, new)
    found = messages(project)
    assert any(m.startswith("chapter/chapter.toml") and fragment in m for m in found), found


def test_answer_folds_of_a_region_that_does_not_parse_or_that_overlap(project):
    edit(project / "reference/diffusion.py", "TIME_DIM = 32", "TIME_DIM = (32")
    found = [m for m in messages(project) if "[[answers]]" in m]
    assert len(found) == 2 and "does not parse as Python on its own" in found[0], found
    edit(project / "reference/diffusion.py", "TIME_DIM = (32", "TIME_DIM = 32")
    toml = project / "chapter/chapter.toml"
    toml.write_text(toml.read_text() + '\n[[answers]]\nexercise = "ex4"\nregion = '
                    '"reference/diffusion.py#core"\nfunction = "q_sample"\n')
    assert [m for m in messages(project) if "[[answers]]" in m] == [
        "chapter/chapter.toml: [[answers]] entry 3: 'q_sample' overlaps another fold"]


# ---------------------------------------------------------------- outcomes stay folded
STEPS_2_HIT = "{{ ring.across.diffusion.steps_2.ring_hit | range_pct }}"


def outside_fold(line: int, what: str, exercise: str) -> str:
    return (f"chapter/chapter.md:{line}: {what} states the outcome of {exercise} outside a fold: "
            f"put it inside {{{{#fold {exercise}: ...}}}} ... {{{{#endfold}}}}, closed until the "
            "learner has predicted")


def test_the_real_prose_states_every_outcome_after_its_question_and_folded(project):
    text = (project / "chapter/chapter.md").read_text()
    asked = text.index("{{#panel predictions}}")
    for stated in ("{{#panel ring}}", "{{#panel ring_seeds}}",
                   "ring.across.diffusion.steps_2.ring_hit", "ring.regression.mean_radius",
                   "{{claim: regressor_collapses}}", "{{claim: few_steps_samples_worse}}"):
        at = text.index(stated)
        assert at > asked, stated
        before = text[:at]
        assert before.count("{{#fold ") == before.count("{{#endfold}}") + 1, stated
    assert messages(project) == []


def test_an_outcome_number_outside_a_fold_fails_naming_file_and_line(project):
    line = append_prose(project, f"A recap: the two-step samples land at {STEPS_2_HIT}.")
    assert messages(project) == [outside_fold(
        line, "{{ ring.across.diffusion.steps_2.ring_hit }}", "ex2")]
    assert cli_check(project) == 1


def test_an_outcome_number_before_the_question_fails_even_when_folded(project):
    path = project / "chapter/chapter.md"
    edit(path, "*samples* an action by removing noise, step by step, from a random guess.",
         f"*samples* an action by removing noise, step by step, from a random guess.\n\n"
         f"{{{{#fold ex2: Early}}}}\n\nTwo steps put {STEPS_2_HIT} on the ring.\n\n"
         "{{#endfold}}")
    fold, number = prose_line(project, "{{#fold ex2: Early}}"), prose_line(project, "Two steps put")
    asked = prose_line(project, "{{#panel predictions}}")
    where = f"the predictions panel, line {asked}"
    assert messages(project) == [
        f"chapter/chapter.md:{fold}: this fold of ex2's outcome comes before its question "
        f"({where}): ask first, then fold the answer",
        f"chapter/chapter.md:{number}: {{{{ ring.across.diffusion.steps_2.ring_hit }}}} states "
        f"the outcome of ex2 before its question ({where}): a learner reads it before "
        "predicting. Move it after the question, inside {{#fold ex2: ...}} ... {{#endfold}}"]


def test_a_fold_must_name_every_exercise_whose_outcome_it_holds(project):
    line = append_prose(project, f"{{{{#fold ex1: Recap}}}}\n\nTwo steps: {STEPS_2_HIT}.\n\n"
                        "{{#endfold}}")
    assert messages(project) == [
        f"chapter/chapter.md:{line + 2}: {{{{ ring.across.diffusion.steps_2.ring_hit }}}} states "
        f"the outcome of ex2 inside the fold of line {line}, which names only ex1: add ex2 to it"]
    edit(project / "chapter/chapter.md", "{{#fold ex1: Recap}}", "{{#fold ex1, ex2: Recap}}")
    assert messages(project) == []


def test_panels_and_claims_that_state_an_outcome_must_be_folded_too(project):
    line = append_prose(project, "{{#panel ring_seeds}}")
    assert messages(project) == [outside_fold(line, "the ring_seeds panel", "ex1"),
                                 outside_fold(line, "the ring_seeds panel", "ex2")]
    path = project / "chapter/chapter.md"
    path.write_text(path.read_text().replace("\n{{#panel ring_seeds}}\n", "\n"))
    # A claim's predicates read the outcome even when the sentence quotes no number.
    edit(path, "{{#endfold}}\n\nThe second panel", "{{#endfold}}\n\nThe regressor gets nowhere."
         "{{claim: regressor_collapses}}\n\nThe second panel")
    line = prose_line(project, "The regressor gets nowhere.")
    assert outside_fold(line, "the claim {{claim: regressor_collapses}}", "ex1") in \
        messages(project)


def test_a_fold_of_an_exercise_that_is_not_predict_then_run_is_refused(project):
    line = append_prose(project, "{{#fold ex3: Nothing}}\n\nWords.\n\n{{#endfold}}")
    assert messages(project) == [
        f"chapter/chapter.md:{line}: this fold names ex3, which is not a predict-then-run "
        "exercise of exercises/ (ex1, ex2)"]


@pytest.mark.parametrize("text, message", [
    ("{{#fold ex1: Open}}\n\nWords.", "this fold is never closed: end it with {{#endfold}}"),
    ("Words.\n\n{{#endfold}}", "{{#endfold}} without a {{#fold ...}} before it"),
    ("{{#fold ex1: A}}\n\n{{#fold ex2: B}}\n\n{{#endfold}}\n\n{{#endfold}}",
     "a fold inside the fold opened at line"),
    # A fold opened in a quote would be closed by the quote's end, its content shown.
    ("> {{#fold ex2: Quoted}}\n\nTwo steps.\n\n{{#endfold}}",
     "a fold opens and closes at the top level of the prose"),
])
def test_a_malformed_fold_stops_the_build_and_fails_the_check(project, text, message):
    from site_render.build import BuildError, build
    append_prose(project, text)
    assert any(message in m for m in messages(project)), messages(project)
    with pytest.raises(BuildError, match=re.escape(message)):
        build(project, project / "site")


def test_the_questions_are_asked_once(project):
    line = append_prose(project, "{{#panel predictions}}")
    first = prose_line(project, "{{#panel predictions}}")
    assert messages(project) == [f"chapter/chapter.md:{line}: a second predictions panel (the "
                                 f"first is at line {first}): each question is asked once, its "
                                 "card's id is the exercise's link target"]


def test_predictions_declared_for_a_missing_exercise_or_panel_are_reported(project):
    edit(project / "chapter/chapter.toml", 'exercise = "ex2"\n', 'exercise = "ex7"\n')
    edit(project / "chapter/chapter.toml", 'panels = ["ring", "ring_seeds", "pusht"]\n\n# Claims',
         'panels = ["ring", "ring_seeds", "pusht", "pushy"]\n\n# Claims')
    found = messages(project)
    assert any(m.startswith("chapter/chapter.toml:") and "no panel pushy" in m for m in found)
    assert "chapter/chapter.toml: [[predictions]] ex7: not a predict-then-run exercise of " \
        "exercises/ (ex1, ex2)" in found


def cli_check(root: Path) -> int:
    from site_render import __main__ as cli
    return cli.main(["--root", str(root), "check"])
