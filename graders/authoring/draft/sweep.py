"""`python -m graders draft predict [--knob NAME] [--dry-run]`: predict-then-run candidates drafted
from measured knob sweeps.

For each knob of graders/authoring/draft/knobs.py, the reference runs `--toy-only` at the exercise
configuration and with the knob turned, at seeds 0-4 (through graders.predict.runs, the path a
learner's check takes; runs of the same configuration and reference code are reused from its
store, outputs/runs/). A knob qualifies on a metric when

- the change (knob minus base, paired by seed) has the same sign at every seed;
- even the smallest of the five changes is at least 1.5 noise bands. The band is 3 sigma_pair,
  sigma_pair = sqrt(2) x the metric's seed-to-seed standard deviation at the exercise
  configuration: the spread of the difference of two runs that differ by seed noise alone, so
  a knob without effect stays inside the band (a normal model exceeds it 0.3 % of the time).
  When the metric's floor, the smallest change worth calling real, is larger, it is the band;
- the mean change clears the effect threshold by at least 2 standard deviations of the change
  across seeds, so a seed not measured here would most likely land on the same choice.

The choices state two numbers: "no real change" is a change smaller than the band (rounded up);
the effect, or its opposite, is a change of at least a threshold about halfway between the band
and the smallest measured change, so the worst seed clears it and pure noise does not reach it
(a change between the two matches no choice). Each choice carries the mechanism a person wrote
for it (knobs.py); the measured one becomes the salted answer, its explanation is sealed with
the numbers. Before a candidate is written, the authoring check
(graders.authoring.predict_claims) runs on it with the sweep's own runs: exactly one answer,
no measurement on which two choices hold, and the intended choice, alone, at every seed.

A kept knob that reproduces an existing predict-then-run exercise (it changes a configuration
key that exercise changes, the same way, and that exercise's intended choice holds on the
knob's measurements at every seed) is reported as a duplicate, not written; one that turns a key
an exercise turns, but is no duplicate, is said to overlap it. A candidate's record (the knob,
its measurements, their direction: the answer; the overlaps) is written beside it for the
instructor, to exercises/drafts/exN.json, never into the exercise file. Exit codes: 0 at
least one candidate drafted (or, with --dry-run, qualified), 1 none, 2 bad usage or a run that
failed.

The parts, beside this file: sweep_effects.py (the runs at seeds 0-4 and whether a knob
qualifies), sweep_duplicates.py (duplicates and overlaps of the existing exercises),
sweep_candidate.py (the candidate file, its record, the authoring check); this module is
the command and its table.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import tempfile
from pathlib import Path

from graders.authoring.draft.knobs import KNOBS, Knob
from graders.authoring.draft.record import free_ids, overlap_text, write_record
from graders.authoring.draft.sweep_candidate import (
    GENERATOR,
    authoring_problems,
    candidate_source,
    draft_record,
)
from graders.authoring.draft.sweep_duplicates import duplicate_of, overlaps_of
from graders.authoring.draft.sweep_effects import (
    MARGIN,
    NOISE_SIGMAS,
    SEEDS,
    SURENESS,
    Effect,
    effects,
    measure,
)
from graders.metadata import MetadataError
from graders.predict.runs import RunProblem, store_dir
from reference.atomic import create_atomic

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


# ---- writing ---------------------------------------------------------------------------------
def _write_new(path: Path, text: str) -> None:
    """Write a file that must not exist yet, atomically: a temporary sibling, hard-linked into
    place (the link fails if someone made the file meanwhile), then the temporary removed."""
    create_atomic(path, text.encode("utf-8"))


# ---- the command -----------------------------------------------------------------------------
@dataclasses.dataclass
class Row:
    knob: Knob
    effect: Effect | None       # the metric asked about (the first that qualifies), or None
    best: Effect                # the largest margin, shown when nothing qualified
    verdict: str = ""
    rank: int | None = None
    overlaps: list[dict] = dataclasses.field(default_factory=list)  # overlaps_of

    @property
    def shown(self) -> Effect:
        return self.effect or self.best


def table(rows: list[Row]) -> str:
    head = ("rank", "knob", "flag", "metric", "change at seeds 0-4", "band", "margin",
            "threshold", "sure", "verdict")
    lines = []
    for row in rows:
        e = row.shown
        lines.append((str(row.rank) if row.rank else "-", row.knob.name, row.knob.flag_text,
                      e.metric.key, " ".join(f"{d:+.3f}" for d in e.deltas), f"{e.band:.3f}",
                      f"{e.margin:.2f}", f"{e.threshold:g}" if e.sign else "-",
                      f"{e.sureness:.1f}" if e.sign else "-",
                      row.verdict + (f" ({overlap_text(row.overlaps)})" if row.overlaps
                                     else "")))
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head) - 1)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    return "\n".join(fmt.format(*x) for x in [head, *lines])


def sweep(knob_names: list[str], root: Path, dry_run: bool,
          say=print) -> tuple[list[Row], list[Path]]:
    """Measure, decide, rank and (unless dry_run) write. (rows in ranked order, files written)."""
    knobs = [KNOBS[n] for n in knob_names]
    runs = measure(knobs)
    rows = []
    for knob in knobs:
        found = effects(knob, runs)
        chosen = next((e for e in found if e.qualifies), None)
        best = max(found, key=lambda e: (e.sign != 0, min(e.margin / MARGIN,
                                                          e.sureness / SURENESS)))
        row = Row(knob, chosen, best)
        if chosen is None:
            row.verdict = f"rejected: {best.why_not()}"
        else:
            dup = duplicate_of(knob, runs, root)
            row.verdict = f"duplicate of {dup}: not written" if dup else "candidate"
            row.overlaps = [] if dup else overlaps_of(knob, root)
        rows.append(row)
    # Teaching value, as far as it is measured: the surest effect first (the mean change beyond
    # the threshold, in seed-to-seed standard deviations), so a learner's one-seed run, and
    # any seed not measured here, lands on the intended choice most surely.
    kept = sorted((r for r in rows if r.verdict == "candidate"), key=lambda r: -r.effect.sureness)
    rest = [r for r in rows if r.verdict != "candidate"]
    rest.sort(key=lambda r: (not r.verdict.startswith("duplicate"), -r.shown.sureness))
    written: list[Path] = []
    for rank, row in enumerate(kept, 1):
        row.rank = rank
        if dry_run:
            row.verdict = "candidate (dry run: not written)"
            continue
        exercise_id = free_ids(root, 1)[0]
        name, source, intended = candidate_source(exercise_id, row.effect)
        with tempfile.TemporaryDirectory(prefix="z2r-draft-") as tmp:
            trial = Path(tmp) / name
            trial.write_text(source, encoding="utf-8")
            with contextlib.redirect_stderr(io.StringIO()):
                problems = authoring_problems(trial, runs, row.knob, intended)
        if problems:
            row.verdict = "failed the authoring check: " + "; ".join(problems)
            continue
        path = root / "exercises" / "suggested" / name
        # The record first: a file without its record would read as a person's exercise.
        write_record(root, exercise_id, name, draft_record(row.effect, row.overlaps))
        _write_new(path, source)
        written.append(path)
        row.verdict = f"drafted {exercise_id}: exercises/suggested/{name}"
    return kept + rest, written


def draft_predict(args) -> int:
    """The `draft predict` entry (graders/cli.py). Exit 0/1/2 as in the module docstring."""
    root = Path(getattr(args, "root", None) or Path(__file__).resolve().parents[3])
    name = getattr(args, "knob", None)
    if name is not None and name not in KNOBS:
        print(f"error: no knob {name!r}; the knobs are: {', '.join(KNOBS)}", file=sys.stderr)
        return EXIT_USAGE
    names = [name] if name else list(KNOBS)
    dry_run = bool(getattr(args, "dry_run", False))
    try:
        rows, written = sweep(names, root, dry_run)
    except RunProblem as err:
        print(f"error: a reference run failed, nothing was written:\n{err}", file=sys.stderr)
        return EXIT_USAGE
    except (MetadataError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"draft predict ({GENERATOR}): {len(names)} knob(s), seeds "
          f"{SEEDS[0]}-{SEEDS[-1]}, runs in {store_dir()}")
    print(table(rows))
    drafted = [r for r in rows if r.rank]
    print(f"\nA knob qualifies when every seed moves the metric the same way, the smallest "
          f"change is at least {MARGIN:g} noise bands (margin; band: {NOISE_SIGMAS:g} sigma_pair "
          "at the exercise configuration, or the metric's floor) and the mean change clears "
          f"the threshold by at least {SURENESS:g} standard deviations across seeds (sure).")
    if written:
        print("Written (candidates, pending promotion): " + ", ".join(
            p.relative_to(root).as_posix() for p in written) + "; each one's record (the "
            "knob and its measured direction: the answer) is in exercises/drafts/, for you, "
            "not the learners.")
        print("Review one:  python -m graders promote EX --dry-run")
    return EXIT_OK if drafted and (written or dry_run) else EXIT_FAIL
