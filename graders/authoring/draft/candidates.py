"""Writing the chosen mutants as draft exercises: the smallest free ids, the exercise file, its
record for the instructor (exercises/drafts/exN.json: the mutation and what qualified it, kept
out of the exercise file since it names the fix), its kill matrix in exercises/solutions/exN/
(regraded in a fresh process before anything is written), all files written atomically."""

from __future__ import annotations

import contextlib
import shutil
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any

from graders.authoring.draft.measure import (
    LOSS_FALL,
    POINTS,
    RADIUS_ERROR_RATIO,
    RING_HIT_DROP,
    SEEDS,
    DraftError,
    Outcome,
    Record,
    Target,
    grading_exercise,
    toy_argv,
)
from graders.authoring.draft.record import overlap_text, write_record
from graders.authoring.draft.region import standalone
from graders.authoring.draft.rewrites import replace_docstring, rewrites
from graders.authoring.templating import render
from graders.authoring.variants import solutions_folder
from graders.metadata import ROOT, Exercise
from graders.metadata.files import code_fingerprint
from reference.atomic import write_text_atomic

VERSION = "1"
GENERATOR = f"draft bughunt {VERSION}"   # the command that drafted it, and its version
REFLECTION = "WHY_LOSS_FALLS"   # the written answer's variable in a drafted file
TEMPLATES = Path(__file__).resolve().parent / "templates"   # the exercise files it writes


def short_text(text: str, width: int) -> str:
    """`text` on one line, cut to `width` characters."""
    text = " ".join(text.replace("\\\n", " ").split())
    return text if len(text) <= width else text[:width - 1] + "…"



# ---- writing ---------------------------------------------------------------------------------
def write_candidates(outcome: Outcome, chosen: list[Record], ids: dict[str, str],
                     root: Path) -> list[tuple[str, Path]]:
    """Each candidate's exercise file and variants folder. The variants are graded once more
    under the candidate's own id (Hypothesis seeds derive from it) with the learner profile
    at another seed, in one evaluator for all candidates: a wrong variant is kept when it fails
    and declares the checks that failed both here and in the kill stage; a correct one (graded
    once per function: the same file for every candidate) when it passes. The promotion gate
    measures the matrix again, with the ci profile and three more seeds."""
    from graders.grading import Job
    from graders.properties.agreement import suggestions
    staging = Path(tempfile.mkdtemp(prefix="z2r-variants-"))
    try:
        plans = []
        jobs, where = [], {}
        for record in chosen:
            exercise_id = ids[record.key]
            folder = solutions_folder(root) / exercise_id
            if folder.exists():
                raise DraftError(f"exercises/solutions/{exercise_id} exists already")
            files = _variant_files(outcome, record, record.target, staging / exercise_id)
            plans.append((record, exercise_id, folder, files))
            for path, _spec, other in files:
                key = (record.target.name, path.name) if other is None else (exercise_id,
                                                                              path.name)
                if key not in where:
                    where[key] = len(jobs)
                    jobs.append(Job(grading_exercise(record.target, exercise_id, root), path,
                                    path.name))
        verdicts = regrade_isolated(jobs, root)
        written = []
        for record, exercise_id, folder, files in plans:
            kept = _kept_variants(record, exercise_id, files, verdicts, where)
            folder.mkdir(parents=True)
            for path, spec in kept:
                text = path.read_text(encoding="utf-8")
                write_text_atomic(folder / path.name,
                                  text.replace("VARIANT = {}", "VARIANT = " + _literal(spec), 1))
            target = record.target
            name = f"{exercise_id}_bughunt_{target.name}_{record.mutant.mutation.operator}.py"
            dest = root / "exercises" / "suggested" / name
            laws = suggestions(target.name) if target.grader["kind"] == "agreement" else []
            # The record first: an exercise file without its record would read as a person's
            # exercise; a record without its file only keeps the id taken.
            write_record(root, exercise_id, name,
                         draft_record(outcome, record, chosen.index(record) + 1, laws))
            write_text_atomic(dest, exercise_source(outcome, record, exercise_id))
            written.append((exercise_id, dest))
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def regrade_isolated(jobs: list[Any], root: Path) -> list[dict]:
    """Grade `jobs` (learner profile, Hypothesis seed 1) in fresh processes, one per graded
    function, each importing only that function's grader: {"state", "failed"} per job.

    Why not here: which checks fail can depend on what else the process has imported (seen:
    reverse_posterior_mean's `linear` fails a mutant after graders.properties.forward_noise
    was imported, and passes it in a process without it, as in `check` and the gate). The
    kill stage ran with every grader imported; a wrong variant declares only the checks that
    failed in both settings."""
    import json
    import subprocess
    groups: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        groups.setdefault(job.exercise.function, []).append(i)
    out: list[dict] = [{}] * len(jobs)
    for indices in groups.values():
        spec = [{"id": jobs[i].exercise.id, "meta": jobs[i].exercise.meta,
                 "path": str(jobs[i].path)} for i in indices]
        done = subprocess.run([sys.executable, "-m", "graders.authoring.draft.candidates",
                               "--regrade"],
                              input=json.dumps(spec), capture_output=True, text=True, cwd=root,
                              timeout=1800)
        if done.returncode != 0:
            raise DraftError(f"regrading the variants failed: {done.stderr.strip()[-500:]}")
        for i, verdict in zip(indices, json.loads(done.stdout), strict=True):
            out[i] = verdict
    return out


def _regrade_main() -> int:
    """The child side of regrade_isolated: JSON jobs on stdin, JSON verdicts on stdout."""
    import json

    from graders.authoring.evidence import hypothesis_run
    from graders.grading import Job, grade_files
    spec = json.loads(sys.stdin.read())
    jobs = [Job(Exercise(s["id"], Path(s["path"]), "suggested", s["meta"], None, ROOT, None),
                Path(s["path"]), Path(s["path"]).name) for s in spec]
    with hypothesis_run("learner", 1), contextlib.redirect_stdout(sys.stderr):
        results = grade_files(jobs)
    print(json.dumps([{"state": r.state, "failed": list(r.extra_data.get("failed_checks", []))}
                      for r in results]))
    return 0


MAX_WRONG = 5   # wrong variants stored per candidate: enough for the matrix, quick to grade


def _literal(value: dict) -> str:
    import pprint
    return pprint.pformat(value, width=96, sort_dicts=False)


def _variant_files(outcome: Outcome, record: Record, target: Target, staging: Path
                   ) -> list[tuple[Path, dict, Record | None]]:
    """(file, VARIANT spec, the mutant it is, None for the solution and the rewrites)."""
    files: list[tuple[Path, dict, Record | None]] = []
    staging.mkdir(parents=True)

    def add(name: str, doc: str, spec: dict, code: str, other: Record | None = None) -> None:
        path = staging / f"{name}.py"
        head, _, body = code.partition("\n\n\n")
        doc = textwrap.fill(doc, 96)
        path.write_text(f'"""{doc}"""\n\n{head.strip()}\n\nVARIANT = {{}}\n\n\n{body.strip()}\n',
                        encoding="utf-8")
        files.append((path, spec, other))

    solution = standalone(target.fn, target.fn.node, target.graded,
                          _solution_text(target, outcome.reference))
    add("solution", f"The reference's own {target.name}, as the fix restores it.",
        {"expect": "pass", "kind": "solution", "summary": f"reference.diffusion.{target.name}"},
        solution)
    for rewrite in rewrites(target.fn, target.graded, outcome.reference):
        add(rewrite.name, f"Correct: {rewrite.summary}.",
            {"expect": "pass", "kind": "correct", "summary": rewrite.summary}, rewrite.source)
    # The function's other mutants, whatever stopped them being candidates (an exercise's
    # own bug included): the regrading keeps those the grader kills.
    others = [r for r in outcome.records if r.target.name == target.name and r is not record
              and r.kill is not None and r.kill["state"] == "failing"][:MAX_WRONG]
    for i, other in enumerate(others):
        m = other.mutant.mutation
        add(f"wrong_{m.operator}_{i}", f"Wrong: {short_text(m.describe(), 200)}.",
            {"expect": "fail", "kind": "wrong", "summary": short_text(
                f"{m.operator}: {m.before} -> {m.after}", 160)}, other.mutant.source, other)
    return files


def _solution_text(target: Target, reference: Path) -> str:
    """The reference function in its own layout, renamed to the graded name."""
    from graders.authoring.draft.region import Source
    source = Source(target.fn, reference.read_text(encoding="utf-8"))
    return source.render([], target.graded, target.fn.node)


def draft_record(outcome: Outcome, record: Record, rank: int, laws: list) -> dict:
    """What the generator changed and what qualified the candidate, for the instructor alone
    (graders/authoring/draft/record.py writes it beside the draft, never into the exercise file)."""
    target, m = record.target, record.mutant.mutation
    toy = {str(seed): t for seed, t in sorted(record.toy.items())}
    measurements = {
        "config": toy_argv(0)[:-2],
        "seeds": list(SEEDS),
        "toy": toy,
        "silent": {"real_inputs": "runs, reference shapes and dtypes, finite",
                   "loss_falls": f"last-100 loss <= {LOSS_FALL} x first-100 at every seed"},
        "consequential": {"ring_hit_drop": RING_HIT_DROP, "radius_error_ratio":
                          RADIUS_ERROR_RATIO, "holds_at_every_seed": True},
        "kill": record.kill,
        "severity": round(record.severity(), 4),
        "teaching_value": record.teaching_value(),
        "rank": rank,
    }
    draft = {"generator": GENERATOR, "kind": "bughunt",
             "mutation": {"function": target.name, "graded": target.graded,
                          "summary": f"{m.operator}: `{m.before}` -> `{m.after}`", **m.as_dict()},
             "measurements": measurements, "grader": target.grader,
             # the exercises that already grade this function: the instructor decides whether
             # a second exercise on it is wanted (the generator ranked it after every other)
             "overlaps": list(target.overlaps)}
    if target.overlaps:
        draft["overlap_note"] = overlap_text(target.overlaps)
    if target.grader["kind"] == "agreement":
        draft["properties_to_add"] = [
            {"property": law.text, "key": law.key} for law in laws]
    return draft


def _kept_variants(record: Record, exercise_id: str, files: list, verdicts: list[dict],
                   where: dict) -> list[tuple[Path, dict]]:
    """The variants that behaved as declared when graded again: a correct one that passes, a
    wrong one that fails a check it failed in the kill stage (that check declared)."""
    kept = []
    for path, spec, other in files:
        key = (record.target.name, path.name) if other is None else (exercise_id, path.name)
        result = verdicts[where[key]]
        if other is None:
            if result["state"] == "passing":
                kept.append((path, spec))
            continue
        before = (other.kill or {}).get("failed", [])
        stable = [c for c in result["failed"] if c in before]
        if result["state"] == "failing" and stable:
            # The first of them in the suite's order only: a later check can fail at one
            # Hypothesis seed and pass at another (seen: `linear` on a weight of 1e8, whose
            # float32 rounding exceeds the allowance only on some draws); the first is the
            # one whose fixed inputs or explicit examples catch it.
            kept.append((path, {**spec, "killed_by": stable[:1]}))
    return kept


def _what_changed(record: Record) -> tuple[str, str, str]:
    """(the part of the toy the bug acts on, what was changed, how to fix it), as the
    candidate's prompt says them."""
    toy = record.target.toy_target
    phase = "training (the forward process)" if toy == "q_sample" else \
        "sampling (the reverse loop)" if toy == "posterior_mean" else \
        "the denoiser's input" if toy == "time_embedding" else "the toy run"
    if record.mutant.mutation.operator == "swap_names":
        return (phase, "two of its arguments are used in each other's place",
                "Fix it by putting them back where they belong, and change nothing else.")
    return (phase, "exactly one expression is changed",
            "Fix it by changing that one expression, and nothing else.")


def exercise_source(outcome: Outcome, record: Record, exercise_id: str) -> str:
    """The candidate's exercise file, in the layout of exercises/suggested/ex3_*.py. It holds
    nothing of what qualified it beyond the symptom the prompt states (draft_record has the
    rest)."""
    target = record.target
    worst = min(t["mutant"]["ring_hit"] for t in record.toy.values())
    ref_hit = min(t["reference"]["ring_hit"] for t in record.toy.values())
    phase, change, fix = _what_changed(record)
    exercise = {
        "id": exercise_id,
        "title": f"Bug hunt (drafted): {target.graded}",
        "kind": "bughunt",
        "points": POINTS,
        "function": target.graded,
        "prompt": (
            f"`{target.graded}({', '.join(target.params)})` below is the chapter's "
            f"`{target.name}` (region `{outcome.region}` of `reference/diffusion.py`), except "
            f"that {change}. Nothing crashes: it returns the right shape and dtype, "
            "and a ring-toy model trained with it still sees its loss fall, yet the samples "
            f"come out wrong (measured: ring_hit at most {worst:.2f} against the reference's "
            f"{ref_hit:.2f} or more, over seeds {', '.join(map(str, SEEDS))}; it acts on "
            f"{phase}).\n\n"
            "1. **Before you change any code**, write one sentence in `WHY_LOSS_FALLS`: why "
            "does the loss keep falling with the bug in place?\n"
            f"2. Run `pytest -k {exercise_id}` and read which checks fail, and on what input.\n"
            f"3. {fix}"),
        "hint": (
            f"Read `{target.graded}` beside the chapter's formula for `{target.name}`, one "
            "term at a time, and evaluate each term by hand on the smallest failing input "
            "the report shows."),
        "reflection": {"variable": REFLECTION,
                       "question": "Why does the training loss still fall with the bug in place?"},
    }
    exercise["grader"] = target.metadata_grader  # graders.grading.suite_for reads it
    exercise["reference"] = target.name          # the generator reads which functions are graded
    stub = replace_docstring(record.mutant.source, target.graded,
                             f"The chapter's {target.name}, with one change (see the prompt).")
    body = stub.partition("\n\n\n")
    intro = textwrap.fill(
        f"`{target.graded}` below is the chapter's `{target.name}`, except that {change}. "
        "It runs, it keeps the shape, and a model trained with it still sees its loss go "
        "down. Find the bug, but first write one sentence in WHY_LOSS_FALLS.", 96)
    origin = textwrap.fill(
        "Drafted by the exercise generator (python -m graders draft bughunt) and measured: "
        "it runs, the loss falls, the samples come out wrong, and the checks catch it.", 96)

    def text() -> str:
        return render(TEMPLATES / "bughunt_candidate.py.j2", exercise_id=exercise_id,
                      graded=target.graded, intro=intro, origin=origin,
                      imports=body[0].strip(), exercise=_literal(exercise),
                      reflection=REFLECTION, function=body[2].strip())

    # A file whose code is still the stub's is not attempted, whatever checks its bug passes
    # (the fingerprint reads neither the metadata nor the answer, so it can be in EXERCISE).
    exercise["stub"] = ""
    exercise["stub"] = code_fingerprint(text(), [REFLECTION])
    return text()




if __name__ == "__main__" and sys.argv[1:] == ["--regrade"]:
    sys.exit(_regrade_main())
