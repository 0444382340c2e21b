"""The page marks the exercise generator's drafts as candidates pending promotion, with what
qualified them kept behind the reveal (it would spoil the answer), on a scratch copy of the
project holding the real metadata reader and generated exercise files."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

from graders.authoring.draft import sweep_candidate, sweep_effects
from graders.authoring.draft.knobs import KNOBS, METRICS
from graders.authoring.draft.record import write_record
from site_render.build import build
from site_render.check import run_checks
from tests.site_render.test_page import make_project

BUGHUNT_DRAFT = textwrap.dedent('''\
    EXERCISE = {"id": "ex8", "title": "Find the bug: a mutant", "kind": "bughunt", "points": 1,
                "prompt": "One line of `f` is wrong.", "hint": "Read it.", "function": "f",
                "grader": "graders.properties.forward_noise"}
    DRAFT = {"generator": "draft bughunt 1", "kind": "bughunt",
             "mutation": {"function": "f", "operator": "drop_sqrt", "line": 3},
             "measurements": {"ring_hit": [0.2, 0.31], "killed_by": "unit_variance"}}


    def f(x):
        return x
    ''')


def card(page: str, exercise_id: str) -> str:
    found = re.search(rf'<article class="exercise [^"]*" id="exercise-{exercise_id}".*?</article>',
                      page, re.S)
    assert found, f"no card for {exercise_id}"
    return found.group(0)


def project_with_drafts(tmp_path: Path) -> Path:
    root = make_project(tmp_path)  # with the real exercises and metadata reader
    e = sweep_effects.Effect(KNOBS["narrow"], METRICS["toy_diffusion_ring_hit"],
                     [0.965, 0.948, 0.98, 0.967, 0.963], [0.40, 0.35, 0.56, 0.35, 0.36])
    for exercise_id, status in (("ex6", "suggested"), ("ex7", "promoted")):
        name, source, _ = sweep_candidate.candidate_source(exercise_id, e)
        (root / "exercises" / status).mkdir(exist_ok=True)
        (root / "exercises" / status / name).write_text(source, encoding="utf-8")
        # what qualified it: the record the generator keeps beside the draft
        write_record(root, exercise_id, name, sweep_candidate.draft_record(e, []))
    # a draft from before the record moved out of the file: the page reads it all the same
    (root / "exercises" / "suggested" / "ex8_bughunt_mutant.py").write_text(BUGHUNT_DRAFT)
    return root


def test_drafts_are_marked_as_generator_candidates_and_their_evidence_waits(tmp_path):
    root = project_with_drafts(tmp_path)
    page = build(root, root / "site").path.read_text(encoding="utf-8")
    main, colophon = page.split('<footer id="colophon"', 1)

    ex6 = card(main, "ex6")
    note = re.search(r'<p class="draft-note">(.*?)</p>', ex6, re.S).group(1)
    assert "generator candidate" in note and "pending promotion" in note
    assert "draft predict 1" in note
    # What qualified it names the measured effect: only inside the closed reveal.
    before, reveal = ex6.split('<details class="reveal"', 1)
    assert "falls at every one of seeds 0-4" not in before
    evidence = re.search(r'<p class="draft-evidence">(.*?)</p>', reveal, re.S).group(1)
    assert "Changed:" in evidence and "--model_dim 16" in evidence
    assert "ring_hit falls at every one of seeds 0-4 (by 0.42 to 0.617)" in evidence

    ex7 = card(main, "ex7")
    assert "promoted after an instructor" in ex7 and "pending promotion" not in ex7

    ex8 = card(main, "ex8")  # another generator's draft, read without knowing its keys
    assert "pending promotion" in ex8
    details = re.search(r'<details class="draft-evidence"><summary>(.*?)</summary>(.*?)</details>',
                        ex8, re.S)
    assert details and "open it once you have solved" in details.group(1)
    assert "function f; operator drop_sqrt; line 3" in details.group(2)
    assert "ring_hit 0.2 to 0.31; killed_by unit_variance" in details.group(2)

    for exercise_id in ("ex1", "ex2", "ex3", "ex4"):  # written by people: no generator mark
        assert "draft-note" not in card(main, exercise_id)
    assert ("<code>ex6</code> Predict, then run: a denoiser a quarter as wide: candidate "
            "(suggested, not yet reviewed); drafted by the exercise generator (<code>"
            "draft predict 1</code>)") in colophon
    assert "<code>ex7</code> Predict, then run: a denoiser a quarter as wide: official " \
           "(promoted); drafted by the exercise generator" in colophon
    assert "<code>ex1</code> Predict, then run: one ring, two models: candidate (suggested, " \
           "not yet reviewed)</li>" in colophon
    assert [str(p) for p in run_checks(root)] == []
