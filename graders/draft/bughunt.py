"""`python -m graders draft bughunt [--region core] [--max N] [--dry-run]`: bug-hunt candidates.

Every mutant of every function of a reference region (graders/draft/mutate.py) is measured in
the evaluator, the only place generated code runs, and kept only when all of this holds:

- **silent**: it runs on the inputs the region really passes the function, returns the
  reference's shape and dtype with finite values, and the short toy training run with it in
  place still shows a falling loss (last 100 iterations at most LOSS_FALL of the first 100);
- **consequential**: at the exercise configuration (graders/run_toy.py's flags) and at every
  seed of SEEDS, the sampled ring is clearly worse than the reference's at the same seed (see
  `consequential` for what "clearly" is, and why ring_hit alone is not enough);
- **gradable**: a grader kills it: the function's property grader when it has one (the one an
  exercise's EXERCISE["grader"] names), else the agreement grader
  (graders/properties/agreement.py).

A mutant that behaves like an existing exercise's file on the grader's inputs (same function,
same outputs) is reported as its duplicate and not written. Survivors are ranked by teaching
value; the best `--max` are written to exercises/suggested/exN_bughunt_*.py (the smallest free
ids) with a DRAFT literal, and their kill matrix to exercises/solutions/exN/: the reference as the
solution, the semantics-preserving rewrites that pass as correct variants, the other killed
mutants of the same function as wrong variants.

Order of the stages, cheapest first, so most mutants cost a few calls: the static checks and the
duplicate test (one evaluator), the kill (graders.grading.grade_files), then the toy runs on
WORKERS evaluators: seed 0 for every mutant left, then the other seeds in the order seed 0
ranks them, until `--max` candidates hold at every seed. A mutant that hangs or crashes its
evaluator costs one time limit; the others go on in a fresh one.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import re
import shutil
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from graders.draft.mutate import (
    Mutant,
    RegionFunction,
    RegionNotFound,
    mutants,
    region_functions,
    replace_docstring,
    rewrites,
    standalone,
)
from graders.metadata import ROOT, Exercise, MetadataError, find_exercises
from graders.variants import solutions_folder

VERSION = "1"
GENERATOR = f"graders.draft.bughunt {VERSION}"
SEEDS = (0, 1, 2)
LOSS_FALL = 0.9          # silent: the smoothed loss must end at most 90 % of where it began
RUN_LIMIT_S = 120.0      # one toy run (two trainings) takes ~5 s; a hang costs this once
WORKERS = 2              # evaluators running toy runs at once (the machine has 2 cores)
# Consequential, at every seed (measured, see `consequential`): ring_hit at least this much
# below the reference's, or the samples' mean |r - 1| at least this many times the reference's.
RING_HIT_DROP = 0.10
RADIUS_ERROR_RATIO = 2.0
POINTS = 6
DEFAULT_MAX = 5          # candidates written without --max: the best few, not every spelling


class DraftError(Exception):
    """Bad usage or a broken environment (exit 2)."""


# ---- what is mutated, and how it is graded ---------------------------------------------------
@dataclasses.dataclass
class Target:
    """One function of the region, the name a learner would write it under, its grader."""
    fn: RegionFunction
    graded: str
    grader: dict          # {"kind": "property", "module": ...} or {"kind": "agreement", ...}
    params: tuple[str, ...]
    toy_target: str       # the reference attribute the toy run replaces

    @property
    def name(self) -> str:
        return self.fn.name

    @property
    def metadata_grader(self) -> str | dict:
        """What the candidate's EXERCISE["grader"] holds (graders.grading.suite_for reads it):
        the property grader's module, or the agreement grader's spec."""
        return self.grader["module"] if self.grader["kind"] == "property" else self.grader


def graded_names() -> dict[str, str]:
    """reference function -> the exercise function that stands for it (graders/run_toy.py)."""
    from graders.run_toy import TARGETS
    return {ref: graded for graded, (ref, _) in TARGETS.items()}


def targets(region: str, root: Path) -> tuple[list[Target], dict[str, str]]:
    """The region's functions that can be graded, and why each other one cannot."""
    from graders.grading import suite_for
    from graders.properties.agreement import gradable
    reference = root / "reference" / "diffusion.py"
    found, skipped = [], {}
    names = graded_names()
    # A function an exercise already grades with a property suite keeps that suite: which one
    # is the exercises' own metadata (EXERCISE["grader"]).
    graded_by = {e.function: e for e in find_exercises(root)
                 if e.function and isinstance(e.grader, str)}
    for fn in region_functions(region, reference):
        graded = names.get(fn.name, fn.name)
        if graded in graded_by:
            exercise = graded_by[graded]
            found.append(Target(fn, graded, {"kind": "property", "module": exercise.grader},
                                tuple(suite_for(exercise).params), fn.name))
            continue
        why = gradable(fn.name, region)
        if why:
            skipped[fn.name] = why
            continue
        from graders.properties.agreement import agreement_suite
        suite = agreement_suite(fn.name, graded, region)
        found.append(Target(fn, graded, {"kind": "agreement", "reference": fn.name,
                                         "region": region}, tuple(suite.params), fn.name))
    return found, skipped


def same_kind(target: Target) -> Callable[[str, str], bool]:
    """Two parameters may be swapped when the region passes them values of one kind (the same
    type, dtype and shape in every real call): x0 and noise, or two schedule numbers."""
    from graders.properties.agreement import real_calls
    calls = real_calls(target.name)
    params = list(target.fn.params)

    def kind(value: Any) -> tuple:
        import torch
        if isinstance(value, torch.Tensor):
            return ("tensor", str(value.dtype), tuple(value.shape))
        return (type(value).__name__,)

    def allowed(a: str, b: str) -> bool:
        i, j = params.index(a), params.index(b)
        return bool(calls) and all(max(i, j) < len(c.args) and kind(c.args[i]) == kind(c.args[j])
                                   for c in calls)
    return allowed


# ---- one mutant's record ---------------------------------------------------------------------
@dataclasses.dataclass
class Record:
    mutant: Mutant
    target: Target
    path: Path
    dropped: str = ""                     # why it is not a candidate ("" while it is)
    kill: dict | None = None              # {"state", "failed", "misconceptions"}
    toy: dict[int, dict] = dataclasses.field(default_factory=dict)   # seed -> metrics
    duplicate_of: str = ""
    same_as: str = ""                     # another mutant with the same behaviour
    behaviour: list | None = None

    @property
    def key(self) -> str:
        m = self.mutant.mutation
        return f"{self.target.name}:{m.operator}:{m.line}:{m.after}"

    confirmed: bool = True                # measured at every seed (False: seed 0 only)

    @property
    def candidate(self) -> bool:
        return not self.dropped

    @property
    def qualified(self) -> bool:
        return self.candidate and self.confirmed

    def severity(self) -> float:
        """Mean ring_hit lost against the reference over the seeds measured."""
        drops = [t["reference"]["ring_hit"] - t["mutant"]["ring_hit"] for t in self.toy.values()]
        return sum(drops) / len(drops) if drops else 0.0

    def killed_by(self) -> str:
        """How the grader kills it: "named" (a property grader diagnoses the mistake by name),
        "diagnosed" (it reports the measured coefficients, no name), "property" (failing
        properties, no diagnosis) or "agreement" (disagreement with the reference alone)."""
        found = (self.kill or {}).get("misconceptions") or []
        if self.target.grader["kind"] != "property":
            return "agreement"
        if not found:
            return "property"
        # A named misconception is a fixed sentence; the graders' fallback quotes numbers.
        return "diagnosed" if re.search(r"(?<![\w.])\d+\.\d+", found[0]) else "named"

    def teaching_value(self) -> float:
        """Strongly consequential (severity, 0..1), scaled by how the grader kills it: a
        named misconception 1, a numeric diagnosis 0.9, a property grader without one 0.75,
        agreement alone 0.5."""
        weight = {"named": 1.0, "diagnosed": 0.9, "property": 0.75}.get(self.killed_by(), 0.5)
        return round(weight * max(self.severity(), 0.0), 4)


# ---- evaluators ------------------------------------------------------------------------------
def _evaluator(files: dict[str, Path]) -> Any:
    from graders.evaluator import Evaluator
    return Evaluator(files)


def _calls(record: Record, evaluator: Any, inputs: list[tuple]) -> list[Any]:
    """The mutant's outputs on `inputs` (None where it raised); raises LearnerStopped."""
    from graders.evaluator import LearnerProblem
    from graders.properties.numerics import clone_args
    fn = evaluator.load(record.path.name, record.target.graded, record.target.params,
                        display=record.path.name)
    out = []
    for args in inputs:
        try:
            out.append(fn(*clone_args(args)))
        except LearnerProblem:
            out.append(None)
    return out


def _each_in_evaluators(items: list[Any], path_of: Callable[[Any], Path],
                        work: Callable[[Any, Any], None],
                        stopped: Callable[[Any, str], None]) -> None:
    """work(item, evaluator) for each item, one evaluator for all of them; an item that stops
    the evaluator (a hang, a crash) is reported through `stopped` and the rest get a fresh
    one."""
    from graders.evaluator import LearnerStopped
    pending = list(items)
    while pending:
        files = {path_of(i).name: path_of(i) for i in pending}
        with _evaluator(files) as evaluator:
            while pending:
                item = pending.pop(0)
                try:
                    work(item, evaluator)
                except LearnerStopped as err:
                    stopped(item, err.message)
                    break


# ---- stage 1: static silence, behaviour, duplicates ------------------------------------------
def probe_inputs(target: Target, suite: Any) -> list[tuple]:
    """The grader's inputs: the region's real calls of the function, then the grader's own
    explicit examples (those that are plain calls)."""
    from graders.properties.agreement import real_calls
    inputs = [c.args for c in real_calls(target.name)]
    for prop in suite.properties:
        for example in (prop.examples() if prop.examples else []):
            if hasattr(example, "args"):
                inputs.append(tuple(example.args))
    return inputs


def _same(a: Any, b: Any) -> bool:
    import torch
    if a is None or b is None:
        return a is None and b is None
    if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
        return False
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    a64, b64 = a.double(), b.double()
    both_nan = a64.isnan() & b64.isnan()
    close = (a64 - b64).abs() <= 1e-6 * (1 + b64.abs())
    return bool((close | both_nan).all())


def static_stage(records: list[Record], suites: dict[str, Any], existing: list[Exercise],
                 say: Callable[[str], None]) -> None:
    """Runs on real inputs with the reference's shapes and dtypes; its behaviour on the
    grader's inputs against the existing exercises' files and the other mutants."""
    import torch

    from graders.properties.agreement import real_calls
    from reference import diffusion as rd
    by_target: dict[str, list[tuple]] = {}
    for r in records:
        by_target.setdefault(r.target.name, probe_inputs(r.target, suites[r.target.name]))
    # The existing exercises' own files (a learner's file, maybe: only in the evaluator).
    existing_out: dict[str, list[tuple[str, list]]] = {}
    names = graded_names()
    for ex in existing:
        ref = next((k for k, v in names.items() if v == ex.function), ex.function)
        if ex.kind in ("bughunt", "completion") and ref in by_target:
            existing_out.setdefault(ref, []).append((ex.id, ex))

    exercise_outputs: dict[str, list[tuple[str, list]]] = {}

    def run_existing(item: tuple[str, Exercise, str], evaluator: Any) -> None:
        ex_id, ex, ref = item
        from graders.evaluator import LearnerProblem
        from graders.properties.numerics import clone_args
        target = next(r.target for r in records if r.target.name == ref)
        try:
            fn = evaluator.load(ex.path.name, ex.function, target.params, display=ex.path.name)
        except LearnerProblem:
            return
        outs = []
        for args in by_target[ref]:
            try:
                outs.append(fn(*clone_args(args)))
            except LearnerProblem:
                outs.append(None)
        exercise_outputs.setdefault(ref, []).append((ex_id, outs))

    items = [(ex_id, ex, ref) for ref, pairs in existing_out.items() for ex_id, ex in pairs]
    _each_in_evaluators(items, lambda i: i[1].path, run_existing, lambda i, why: None)

    def run_mutant(record: Record, evaluator: Any) -> None:
        from graders.evaluator import LearnerProblem
        try:
            outs = _calls(record, evaluator, by_target[record.target.name])
        except LearnerProblem as err:
            record.dropped = f"does not load: {err}"
            return
        record.behaviour = outs
        calls = real_calls(record.target.name)
        oracle = getattr(rd, record.target.name)
        for call, out in zip(calls, outs, strict=False):
            with torch.inference_mode(False):
                want = oracle(*[a.clone() if isinstance(a, torch.Tensor) else a
                                for a in call.args])
            if out is None or not isinstance(out, torch.Tensor):
                record.dropped = "not silent: raises or returns no tensor on the region's inputs"
                return
            if out.shape != want.shape or out.dtype != want.dtype:
                record.dropped = (f"not silent: returns {str(out.dtype)[6:]} {tuple(out.shape)}"
                                  f" where the reference returns {str(want.dtype)[6:]} "
                                  f"{tuple(want.shape)}")
                return
            if not bool(torch.isfinite(out).all()):
                record.dropped = "not silent: non-finite values on the region's inputs"
                return
        for ex_id, ex_outs in exercise_outputs.get(record.target.name, []):
            if all(_same(a, b) for a, b in zip(outs, ex_outs, strict=True)):
                record.duplicate_of = ex_id
                record.dropped = f"duplicate of {ex_id} (same function, same outputs on the " \
                                 "grader's inputs)"
                return

    def stopped(record: Record, why: str) -> None:
        record.dropped = f"not silent: stops the evaluator ({why})"

    _each_in_evaluators(records, lambda r: r.path, run_mutant, stopped)
    kept: dict[str, list[Record]] = {}
    for r in records:
        if r.dropped or r.behaviour is None:
            continue
        twin = next((o for o in kept.get(r.target.name, [])
                     if all(_same(a, b) for a, b in zip(r.behaviour, o.behaviour, strict=True))),
                    None)
        if twin is not None:
            r.same_as = twin.key
            r.dropped = f"same behaviour as {twin.mutant.mutation.describe()}"
        else:
            kept.setdefault(r.target.name, []).append(r)
    say(f"static stage: {sum(r.candidate for r in records)} of {len(records)} mutants run "
        "silently and behave differently from every exercise and from each other")


# ---- stage 2: the kill -----------------------------------------------------------------------
def grading_exercise(target: Target, exercise_id: str, root: Path,
                     path: Path | None = None) -> Exercise:
    """An Exercise for grading files as the candidate would be graded (the id seeds it)."""
    meta = {"id": exercise_id, "title": f"draft {target.graded}", "kind": "bughunt",
            "points": POINTS, "function": target.graded, "prompt": "draft", "hint": "draft"}
    meta["grader"] = target.metadata_grader
    return Exercise(exercise_id, path or root / "exercises" / "suggested" / "draft.py",
                    "suggested", meta, None, root, None)


def kill_stage(records: list[Record], root: Path, say: Callable[[str], None]) -> None:
    """Grade every live mutant (and every duplicate: it may become a wrong variant) with its
    function's grader, one evaluator. The learner profile (20 examples a property, a third of
    ci's) is enough to tell killed from not; a candidate's wrong variants are graded again
    under its own id when it is written, and declare the checks that failed both times."""
    from graders.grading import Job, grade_files
    from graders.instructor.evidence import hypothesis_run
    live = [r for r in records if r.candidate or (r.duplicate_of and r.behaviour is not None)]
    jobs = [Job(grading_exercise(r.target, "ex0", root), r.path, r.path.name) for r in live]
    with hypothesis_run("learner"), contextlib.redirect_stdout(sys.stderr):
        results = grade_files(jobs)
    for r, result in zip(live, results, strict=True):
        r.kill = {"state": result.state,
                  "failed": list(result.extra_data.get("failed_checks", [])),
                  "misconceptions": list(result.extra_data.get("misconceptions", []))}
        if result.state != "failing" and r.candidate:
            r.dropped = f"not gradable: the grader finds it {result.state}"
    say(f"kill stage: {sum(r.candidate for r in records)} mutants killed by their grader")


# ---- stage 3: the toy runs -------------------------------------------------------------------
def toy_argv(seed: int) -> list[str]:
    from graders.run_toy import ARGV
    argv = list(ARGV)
    if "--seed" in argv:
        i = argv.index("--seed")
        del argv[i:i + 2]
    return argv + ["--seed", str(seed)]


def ring_metrics(samples: Any, loss_first: float, loss_last: float) -> dict:
    from reference.diffusion import ring_stats
    stats = ring_stats(samples)
    radius = samples.norm(dim=1)
    finite = radius[radius.isfinite()]
    error = float((finite - 1).abs().mean()) if len(finite) else math.inf
    return {"ring_hit": round(stats["ring_hit"], 4), "modes_covered": stats["modes_covered"],
            "mean_radius": round(stats["mean_radius"], 4) if math.isfinite(
                stats["mean_radius"]) else None,
            "radius_error": round(error, 4) if math.isfinite(error) else None,
            "loss_first": round(loss_first, 4), "loss_last": round(loss_last, 4)}


def loss_falls(m: dict) -> bool:
    return math.isfinite(m["loss_first"]) and math.isfinite(m["loss_last"]) \
        and m["loss_last"] <= LOSS_FALL * m["loss_first"]


def consequential(reference: dict, mutant: dict) -> bool:
    """Clearly worse than the reference at one seed: ring_hit at least RING_HIT_DROP lower,
    or fewer of the 8 sectors covered, or the radial error (mean |r - 1|) RADIUS_ERROR_RATIO
    times the reference's. Measured at the exercise configuration, the reference's ring_hit
    spans 0.95-0.98 over seeds 0-2 and its radial error 0.06-0.08, so each margin is several
    times the spread between seeds."""
    if mutant["radius_error"] is None:
        return True
    return (reference["ring_hit"] - mutant["ring_hit"] >= RING_HIT_DROP
            or mutant["modes_covered"] < reference["modes_covered"]
            or mutant["radius_error"] >= RADIUS_ERROR_RATIO * reference["radius_error"])


def toy_stage(records: list[Record], say: Callable[[str], None], needed: int | None = None,
              workers: int = WORKERS) -> dict[int, dict]:
    """Seed 0 for every live mutant; then the other seeds, best first by seed 0's ranking,
    until `needed` candidates hold at every seed (None: all of them)."""
    from graders.evaluator import LearnerProblem, LearnerStopped, run_toy
    references: dict[int, dict] = {}

    def one(record: Record, seed: int, evaluator: Any) -> None:
        fn = evaluator.load(record.path.name, record.target.graded, record.target.params,
                            display=record.path.name)
        runs = run_toy(evaluator, fn, record.target.toy_target, toy_argv(seed),
                       seconds=RUN_LIMIT_S)
        ref = runs["reference"]
        if "error" in ref:
            raise DraftError(f"the reference's own toy run failed: {ref['error']}")
        references[seed] = ring_metrics(ref["samples"], ref["loss_first"], ref["loss_last"])
        mine = runs["yours"]
        if "error" in mine:
            record.dropped = f"not silent: the toy run stops ({mine['error'][:80]})"
            return
        metrics = ring_metrics(mine["samples"], mine["loss_first"], mine["loss_last"])
        record.toy[seed] = {"reference": references[seed], "mutant": metrics}
        if not loss_falls(metrics):
            record.dropped = (f"not silent: the loss does not fall at seed {seed} "
                              f"({metrics['loss_first']:.3g} -> {metrics['loss_last']:.3g})")
        elif not consequential(references[seed], metrics):
            record.dropped = (f"not consequential at seed {seed} (ring_hit "
                              f"{metrics['ring_hit']:.2f} vs {references[seed]['ring_hit']:.2f}"
                              f", radial error {metrics['radius_error']} vs "
                              f"{references[seed]['radius_error']})")

    def worker(tasks: list[tuple[Record, int]]) -> None:
        pending = list(tasks)
        while pending:
            files = {r.path.name: r.path for r, _ in pending}
            with _evaluator(files) as evaluator:
                while pending:
                    record, seed = pending.pop(0)
                    if record.dropped:
                        continue
                    try:
                        one(record, seed, evaluator)
                    except LearnerProblem as err:
                        record.dropped = f"not silent: {err}"
                    except LearnerStopped as err:
                        record.dropped = f"not silent: the toy run was stopped ({err.message})"
                        break

    def run(tasks: list[tuple[Record, int]]) -> None:
        lanes = [tasks[i::workers] for i in range(workers)]
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(worker, [lane for lane in lanes if lane]))

    run([(r, SEEDS[0]) for r in records if r.candidate])
    say(f"toy stage, seed {SEEDS[0]}: {sum(r.candidate for r in records)} mutants silent and "
        "consequential")
    # The other seeds in the order seed 0 ranks them, until `needed` hold at every seed: the
    # rest are reported as measured at seed 0 only, never drafted.
    waiting = rank([r for r in records if r.candidate])
    for r in waiting:
        r.confirmed = False
    confirmed = 0
    while waiting and (needed is None or confirmed < needed):
        batch_size = len(waiting) if needed is None else max(workers, needed - confirmed)
        batch, waiting = waiting[:batch_size], waiting[batch_size:]
        run([(r, seed) for r in batch for seed in SEEDS[1:]])
        for r in batch:
            r.confirmed = r.candidate
        confirmed += sum(r.candidate for r in batch)
    say(f"toy stage, seeds {', '.join(map(str, SEEDS))}: {confirmed} mutants silent and "
        f"consequential at every seed" + (f"; {len(waiting)} more measured at seed "
                                          f"{SEEDS[0]} only" if waiting else ""))
    return references


# ---- the whole run ---------------------------------------------------------------------------
@dataclasses.dataclass
class Outcome:
    region: str
    records: list[Record]
    skipped: dict[str, str]
    references: dict[int, dict]
    ranked: list[Record]
    seconds: float
    reference: Path
    written: list[tuple[str, Path]] = dataclasses.field(default_factory=list)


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


def rank(records: list[Record]) -> list[Record]:
    """Best teaching value first; among equal values, a function and an operator not yet
    chosen first, so that the first few candidates are not one bug in five spellings."""
    left = sorted(records, key=lambda r: r.key)
    out: list[Record] = []
    while left:
        def order(r: Record) -> tuple:
            same_fn = sum(o.target.name == r.target.name for o in out)
            same_op = sum(o.mutant.mutation.operator == r.mutant.mutation.operator for o in out)
            return (-r.teaching_value(), same_fn + same_op, r.key)
        best = min(left, key=order)
        out.append(best)
        left.remove(best)
    return out


# ---- the table -------------------------------------------------------------------------------
def _short(text: str, width: int) -> str:
    text = " ".join(text.replace("\\\n", " ").split())
    return text if len(text) <= width else text[:width - 1] + "…"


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
                     f"{_short(f'{m.operator} `{m.after}`', 43):<44}{grader:<10}{hits:<40}"
                     f"{first['loss_first']:.2f}->{first['loss_last']:.2f}    "
                     f"{r.teaching_value():<6.3f}")
        if r.kill["misconceptions"]:
            lines.append(f"{'':<11}misconception: {_short(r.kill['misconceptions'][0], 110)}")
    if not outcome.ranked:
        lines.append("(none qualified)")
    early = [r for r in outcome.records if r.candidate and not r.confirmed]
    if early:
        lines += ["", f"Also silent, gradable and consequential at seed {SEEDS[0]}, ranked below "
                  "the candidates above (the other seeds not measured; --max N measures more):"]
        for r in rank(early):
            m = r.mutant.mutation
            t = r.toy[SEEDS[0]]
            lines.append(f"  {r.target.name:<16}{_short(f'{m.operator} `{m.after}`', 50):<52}"
                         f"ring_hit {t['mutant']['ring_hit']:.2f}/{t['reference']['ring_hit']:.2f}"
                         f", {r.killed_by()}")
    lines += ["", "Not drafted:"]
    for r in outcome.records:
        if r.candidate:
            continue
        if r.same_as:
            continue  # counted below
        m = r.mutant.mutation
        lines.append(f"  {r.target.name:<16}{_short(f'{m.operator} `{m.after}`', 50):<52}"
                     f"{_short(r.dropped, 110)}")
    twins = sum(bool(r.same_as) for r in outcome.records)
    if twins:
        lines.append(f"  ({twins} more behave exactly like a mutant listed above)")
    for name, why in outcome.skipped.items():
        lines.append(f"  {name:<16}{'(every mutant)':<52}{_short(why, 110)}")
    return "\n".join(lines)


# ---- writing ---------------------------------------------------------------------------------
def free_ids(root: Path, count: int) -> list[str]:
    taken = {e.id for e in find_exercises(root)}
    taken |= {p.name for p in solutions_folder(root).iterdir() if p.is_dir()}
    for status in ("suggested", "promoted"):
        folder = root / "exercises" / status
        if folder.is_dir():
            taken |= {p.name.split("_", 1)[0] for p in folder.glob("ex*_*.py")}
    out, n = [], 1
    while len(out) < count:
        if f"ex{n}" not in taken:
            out.append(f"ex{n}")
        n += 1
    return out


def _atomic_write(path: Path, text: str) -> None:
    import os
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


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
            kept = []
            for path, spec, other in files:
                key = (record.target.name, path.name) if other is None else (exercise_id,
                                                                              path.name)
                result = verdicts[where[key]]
                if other is None:
                    if result["state"] == "passing":
                        kept.append((path, spec))
                    continue
                before = (other.kill or {}).get("failed", [])
                stable = [c for c in result["failed"] if c in before]
                if result["state"] == "failing" and stable:
                    # The first of them in the suite's order only: a later check can fail at
                    # one Hypothesis seed and pass at another (seen: `linear` on a weight of
                    # 1e8, whose float32 rounding exceeds the allowance only on some draws);
                    # the first is the one whose fixed inputs or explicit examples catch it.
                    kept.append((path, {**spec, "killed_by": stable[:1]}))
            folder.mkdir(parents=True)
            for path, spec in kept:
                text = path.read_text(encoding="utf-8")
                _atomic_write(folder / path.name,
                              text.replace("VARIANT = {}", "VARIANT = " + _literal(spec), 1))
            target = record.target
            name = f"{exercise_id}_bughunt_{target.name}_{record.mutant.mutation.operator}.py"
            dest = root / "exercises" / "suggested" / name
            laws = suggestions(target.name) if target.grader["kind"] == "agreement" else []
            _atomic_write(dest, exercise_source(outcome, record, exercise_id,
                                                chosen.index(record) + 1, laws))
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
        done = subprocess.run([sys.executable, "-m", "graders.draft.bughunt", "--regrade"],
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

    from graders.grading import Job, grade_files
    from graders.instructor.evidence import hypothesis_run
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
        add(f"wrong_{m.operator}_{i}", f"Wrong: {_short(m.describe(), 200)}.",
            {"expect": "fail", "kind": "wrong", "summary": _short(
                f"{m.operator}: {m.before} -> {m.after}", 160)}, other.mutant.source, other)
    return files


def _solution_text(target: Target, reference: Path) -> str:
    """The reference function in its own layout, renamed to the graded name."""
    from graders.draft.mutate import Source
    source = Source(target.fn, reference.read_text(encoding="utf-8"))
    return source.render([], target.graded, target.fn.node)


def exercise_source(outcome: Outcome, record: Record, exercise_id: str, rank: int,
                    laws: list) -> str:
    """The candidate's exercise file, in the layout of exercises/suggested/ex3_*.py."""
    target, m = record.target, record.mutant.mutation
    toy = {str(seed): t for seed, t in sorted(record.toy.items())}
    worst = min(t["mutant"]["ring_hit"] for t in record.toy.values())
    ref_hit = min(t["reference"]["ring_hit"] for t in record.toy.values())
    phase = "training (the forward process)" if target.toy_target == "q_sample" else \
        "sampling (the reverse loop)" if target.toy_target == "posterior_mean" else \
        "the denoiser's input" if target.toy_target == "time_embedding" else "the toy run"
    if m.operator == "swap_names":
        change = "two of its arguments are used in each other's place"
        fix = "Fix it by putting them back where they belong, and change nothing else."
    else:
        change = "exactly one expression is changed"
        fix = "Fix it by changing that one expression, and nothing else."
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
        "reflection": {"variable": "WHY_LOSS_FALLS",
                       "question": "Why does the training loss still fall with the bug in place?"},
    }
    exercise["grader"] = target.metadata_grader  # graders.grading.suite_for reads it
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
             "mutation": {"function": target.name, "graded": target.graded, **m.as_dict()},
             "measurements": measurements, "grader": target.grader}
    if target.grader["kind"] == "agreement":
        draft["properties_to_add"] = [
            {"property": law.text, "key": law.key} for law in laws]
    stub = replace_docstring(record.mutant.source, target.graded,
                             f"The chapter's {target.name}, with one change (see the prompt).")
    body = stub.partition("\n\n\n")
    intro = textwrap.fill(
        f"`{target.graded}` below is the chapter's `{target.name}`, except that {change}. "
        "It runs, it keeps the shape, and a model trained with it still sees its loss go "
        "down. Find the bug, but first write one sentence in WHY_LOSS_FALLS.", 96)
    origin = textwrap.fill(
        "Drafted by the exercise generator (python -m graders draft bughunt); the DRAFT "
        "literal says what was changed and what qualified it.", 96)
    return (f'"""{exercise_id} — bug hunt (a drafted candidate): {target.graded}.\n\n'
            f"{intro}\n\n"
            f"    pytest -k {exercise_id}                      (checks this file)\n"
            f"    python -m graders check {exercise_id}        (the same, as a report)\n\n"
            f'{origin}\n"""\n\n'
            f"{body[0].strip()}\n\n"
            "# Metadata, read by the graders and the page without running this file (keep it a "
            "literal).\n"
            f"EXERCISE = {_literal(exercise)}\n\n"
            "# Written by `python -m graders promote`; leave it as it is.\nPROMOTION = None\n\n"
            "# Written by the exercise generator: the mutation and the measurements behind it.\n"
            f"DRAFT = {_literal(draft)}\n\n"
            "# Your one sentence, before you fix anything (not graded; your instructor reads "
            'it):\nWHY_LOSS_FALLS = ""\n\n\n'
            f"{body[2].strip()}\n")


# ---- the command -----------------------------------------------------------------------------
def draft_bughunt(args: argparse.Namespace) -> int:
    """The CLI verb: 0 when at least one candidate was drafted (or, with --dry-run, ranked),
    1 when none qualified, 2 on bad usage."""
    root = Path(getattr(args, "root", ROOT))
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
                             or "nothing") + f" ({outcome.seconds:.0f} s of measuring).")
        print("Review each with:  python -m graders promote EX --dry-run")
        return 0 if outcome.written else 1
    except (DraftError, MetadataError, OSError) as err:
        print(f"error: draft bughunt stopped: {err}", file=sys.stderr)
        return 2
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__" and sys.argv[1:] == ["--regrade"]:
    sys.exit(_regrade_main())
