"""`python -m graders draft bughunt [--region core] [--max N] [--dry-run]`: bug-hunt candidates.

Every mutant of every function of a reference region (mutate.py) is measured in the
evaluator, the only place generated code runs, and kept only when all of this holds:

- **silent**: it runs on the inputs the region really passes the function, returns the
  reference's shape and dtype with finite values, and the short toy training run with it in
  place still shows a falling loss (last 100 iterations at most LOSS_FALL of the first 100);
- **consequential**: at the exercise configuration (graders/experiment.py's flags) and at every
  seed of SEEDS, the sampled ring is clearly worse than the reference's at the same seed (see
  `consequential` for what "clearly" is, and why ring_hit alone is not enough);
- **gradable**: a grader kills it: the function's property grader when it has one (the one an
  exercise's EXERCISE["grader"] names), else the agreement grader
  (graders/properties/agreement.py).

A mutant that behaves like an existing exercise's file on the grader's inputs (same function,
same outputs) is reported as its duplicate and not written. Survivors are ranked by teaching
value, functions no exercise grades first (which ones an exercise grades is read from the
exercises' metadata: EXERCISE["reference"]); a candidate of a graded function is said to overlap
that exercise, in the table and in its record. The best `--max` are written to
exercises/suggested/exN_bughunt_*.py (the smallest free ids), with their record (the mutation,
what qualified it, the overlaps) in exercises/drafts/exN.json, beside the draft for the
instructor and never in the exercise file (it names the fix), and their kill matrix to
exercises/solutions/exN/: the reference as the solution, the semantics-preserving rewrites that
pass as correct variants, the other killed mutants of the same function as wrong variants.

Order of the stages, cheapest first, so most mutants cost a few calls: the static checks and the
duplicate test (one evaluator), the kill (graders.grading.grade_files), then the toy runs on
WORKERS evaluators: seed 0 for every mutant left, then the other seeds in the order seed 0
ranks them, until `--max` candidates hold at every seed. A mutant that hangs or crashes its
evaluator costs one time limit; the others go on in a fresh one.

The stages' thresholds (LOSS_FALL, SEEDS, WORKERS) and the kill are in measure.py, the static
checks in static_checks.py, the toy runs (`consequential`) in toy_runs.py; writing the chosen
candidates is candidates.py (all beside this file).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from graders.authoring.draft.candidates import short_text, write_candidates
from graders.authoring.draft.measure import (
    SEEDS,
    DraftError,
    Outcome,
    Record,
    grading_exercise,
    kill_stage,
    rank,
    same_kind,
    targets,
    toy_argv,
)
from graders.authoring.draft.mutate import Mutation, mutants
from graders.authoring.draft.record import free_ids, overlap_text
from graders.authoring.draft.region import RegionNotFound
from graders.authoring.draft.static_checks import static_stage
from graders.authoring.draft.toy_runs import toy_stage
from graders.metadata import ROOT, MetadataError, find_exercises

DEFAULT_MAX = 5          # candidates written without --max: the best few, not every spelling


def generate(root: Path, region: str = "core", functions: tuple[str, ...] | None = None,
             say: Callable[[str], None] = print, needed: int | None = None
             ) -> tuple[Outcome, Path]:
    """Measure every mutant of the region's gradable functions (`functions`: only these),
    confirming at every seed at least `needed` candidates (None: every one that qualifies).
    Returns the outcome and the scratch folder holding the mutants' files (the caller
    removes it)."""
    start = time.perf_counter()
    report = say

    def say(text: str) -> None:
        report(f"[{time.perf_counter() - start:5.0f} s] {text}")

    found, skipped = targets(region, root)
    if functions:
        found = [t for t in found if t.name in functions]
    scratch = Path(tempfile.mkdtemp(prefix="z2r-draft-"))
    records: list[Record] = []
    suites = {}
    from graders.grading import suite_for
    for target in found:
        suites[target.name] = suite_for(grading_exercise(target, "ex0", root))
        for i, mutant in enumerate(mutants(target.fn, target.graded,
                                           root / "reference" / "diffusion.py",
                                           same_kind(target))):
            path = scratch / f"m{len(records):03d}_{target.name}_{i}.py"
            path.write_text(mutant.source, encoding="utf-8")
            records.append(Record(mutant, target, path))
    say(f"{len(records)} mutants of {len(found)} gradable functions of region {region!r}"
        + (f"; not gradable: {', '.join(skipped)}" if skipped else ""))
    existing = find_exercises(root)
    static_stage(records, suites, existing, say)
    kill_stage(records, root, say)
    references = toy_stage(records, say, needed)
    ranked = rank([r for r in records if r.qualified])
    return Outcome(region, records, skipped, references, ranked, time.perf_counter() - start,
                   root / "reference" / "diffusion.py"), scratch


# ---- the table -------------------------------------------------------------------------------
def _mutation_text(m: Mutation, width: int) -> str:
    """A mutation as the table shows it, with its line: the same change at two places of one
    function (the two `1 - acp_t` of posterior_mean) reads as two rows."""
    return short_text(f"line {m.line}: {m.operator} `{m.after}`", width)


def table(outcome: Outcome, ids: dict[str, str] | None = None) -> str:
    ids = ids or {}
    lines = [f"Bug-hunt candidates from region {outcome.region!r}, ranked by teaching value "
             f"(seeds {', '.join(map(str, SEEDS))}; toy {' '.join(toy_argv(0)[:-2])})", ""]
    head = (f"{'rank':<5}{'id':<6}{'function':<16}{'mutation':<44}{'grader':<10}"
            f"{'ring_hit mutant / reference per seed':<40}{'loss':<14}{'value':<6}")
    lines += [head, "-" * len(head)]
    for place, r in enumerate(outcome.ranked, start=1):
        m = r.mutant.mutation
        hits = "  ".join(f"{t['mutant']['ring_hit']:.2f}/{t['reference']['ring_hit']:.2f}"
                         for _, t in sorted(r.toy.items()))
        first = r.toy[SEEDS[0]]["mutant"]
        grader = r.killed_by()
        lines.append(f"{place:<5}{ids.get(r.key, '-'):<6}{r.target.name:<16}"
                     f"{_mutation_text(m, 43):<44}{grader:<10}{hits:<40}"
                     f"{first['loss_first']:.2f}->{first['loss_last']:.2f}    "
                     f"{r.teaching_value():<6.3f}")
        if r.kill["misconceptions"]:
            lines.append(f"{'':<11}misconception: {short_text(r.kill['misconceptions'][0], 110)}")
        if r.target.overlaps:
            lines.append(f"{'':<11}{overlap_text(r.target.overlaps)} (ranked after every "
                         "function no exercise grades)")
    if not outcome.ranked:
        lines.append("(none qualified)")
    early = [r for r in outcome.records if r.candidate and not r.confirmed]
    if early:
        lines += ["", f"Also silent, gradable and consequential at seed {SEEDS[0]}, ranked below "
                  "the candidates above (the other seeds not measured; --max N measures more):"]
        for r in rank(early):
            m = r.mutant.mutation
            t = r.toy[SEEDS[0]]
            lines.append(f"  {r.target.name:<16}{_mutation_text(m, 50):<52}"
                         f"ring_hit {t['mutant']['ring_hit']:.2f}/{t['reference']['ring_hit']:.2f}"
                         f", {r.killed_by()}")
    lines += ["", "Not drafted:"]
    for r in outcome.records:
        if r.candidate:
            continue
        if r.same_as:
            continue  # counted below
        m = r.mutant.mutation
        lines.append(f"  {r.target.name:<16}{_mutation_text(m, 50):<52}"
                     f"{short_text(r.dropped, 110)}")
    twins = sum(bool(r.same_as) for r in outcome.records)
    if twins:
        lines.append(f"  ({twins} more behave exactly like a mutant listed above)")
    for name, why in outcome.skipped.items():
        lines.append(f"  {name:<16}{'(every mutant)':<52}{short_text(why, 110)}")
    return "\n".join(lines)


def overlap_notes(outcome: Outcome, chosen: list[Record], ids: dict[str, str]) -> list[str]:
    """A line for each chosen candidate of a function an exercise already grades, and why it
    was drafted anyway (rank puts the others first, so every one of those is chosen too)."""
    fresh = sum(not r.target.overlaps for r in outcome.ranked)
    why = ("no candidate of a function no exercise grades qualified" if not fresh else
           f"only {fresh} candidate(s) of functions no exercise grades qualified, each drafted "
           "first")
    return [f"Note: {ids[r.key]} {overlap_text(r.target.overlaps)} ({why})."
            for r in chosen if r.target.overlaps]


# ---- the command -----------------------------------------------------------------------------
def draft_bughunt(args: argparse.Namespace) -> int:
    """The CLI verb: 0 when at least one candidate was drafted (or, with --dry-run, ranked),
    1 when none qualified, 2 on bad usage."""
    root = Path(getattr(args, "root", None) or ROOT)
    limit = args.max if args.max is not None else DEFAULT_MAX
    if limit < 1:
        print("error: --max must be at least 1", file=sys.stderr)
        return 2
    try:
        # `functions` is not a command-line option: the tests and the bench narrow a run
        outcome, scratch = generate(root, args.region, getattr(args, "functions", None),
                                    say=lambda s: print(s, file=sys.stderr), needed=limit)
    except RegionNotFound as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (DraftError, MetadataError, OSError) as err:
        print(f"error: draft bughunt stopped: {err}", file=sys.stderr)
        return 2
    try:
        chosen = outcome.ranked[:limit]
        ids = dict(zip((r.key for r in chosen), free_ids(root, len(chosen)), strict=True))
        if args.dry_run:
            print(table(outcome, ids))
            print(f"\nDry run: the best {len(chosen)} of {len(outcome.ranked)} would be written as "
                  f"{', '.join(ids.values()) or 'none'}; nothing was written "
                  f"({outcome.seconds:.0f} s).")
            return 0 if chosen else 1
        outcome.written = write_candidates(outcome, chosen, ids, root)
        print(table(outcome, ids))
        print("\nWrote: " + (", ".join(f"{i} ({p.relative_to(root)})" for i, p in outcome.written)
                             or "nothing") + f" ({outcome.seconds:.0f} s of measuring); each "
              "one's record (the mutation and what qualified it: it names the fix) is in "
              "exercises/drafts/, for you, not the learners.")
        for note in overlap_notes(outcome, chosen, ids):
            print(note)
        print("Review each with:  python -m graders promote EX --dry-run")
        return 0 if outcome.written else 1
    except (DraftError, MetadataError, OSError) as err:
        print(f"error: draft bughunt stopped: {err}", file=sys.stderr)
        return 2
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
