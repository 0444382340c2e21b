"""Measuring mutants, the stages of `python -m graders draft bughunt` (bughunt.py beside this
file says what each stage keeps): what is mutated and how it is graded, one record per mutant, the
static checks and duplicates, the kill, the toy runs at SEEDS. Generated code runs in the
evaluator only."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from graders.authoring.draft.mutate import (
    Mutant,
    RegionFunction,
    region_functions,
)
from graders.authoring.draft.record import graded_functions, reference_of
from graders.metadata import Exercise, find_exercises

SEEDS = (0, 1, 2)
LOSS_FALL = 0.9          # silent: the smoothed loss must end at most 90 % of where it began
RUN_LIMIT_S = 120.0      # one toy run (two trainings) takes ~5 s; a hang costs this once
WORKERS = 2              # evaluators running toy runs at once (the machine has 2 cores)
# Consequential, at every seed (measured, see `consequential`): ring_hit at least this much
# below the reference's, or the samples' mean |r - 1| at least this many times the reference's.
RING_HIT_DROP = 0.10
RADIUS_ERROR_RATIO = 2.0
POINTS = 6               # a drafted exercise's points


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
    # the exercises that already grade this function ({"exercise", "function"}, from their
    # metadata): a draft of it teaches what they teach, so it ranks after every other
    overlaps: list[dict] = dataclasses.field(default_factory=list)

    @property
    def name(self) -> str:
        return self.fn.name

    @property
    def metadata_grader(self) -> str | dict:
        """What the candidate's EXERCISE["grader"] holds (graders.grading.suite_for reads it):
        the property grader's module, or the agreement grader's spec."""
        return self.grader["module"] if self.grader["kind"] == "property" else self.grader


def targets(region: str, root: Path) -> tuple[list[Target], dict[str, str]]:
    """The region's functions that can be graded, and why each other one cannot."""
    from graders.grading import suite_for
    from graders.properties.agreement import gradable
    reference = root / "reference" / "diffusion.py"
    found, skipped = [], {}
    exercises = find_exercises(root)
    # Which exercises grade which reference function is their own metadata (graded_functions);
    # a function one grades with a property suite keeps that suite and its graded name.
    overlaps = graded_functions(root)
    by_suite = {reference_of(e): e for e in reversed(exercises)
                if reference_of(e) and isinstance(e.grader, str)}
    for fn in region_functions(region, reference):
        if fn.name in by_suite:
            exercise = by_suite[fn.name]
            found.append(Target(fn, exercise.function,
                                {"kind": "property", "module": exercise.grader},
                                tuple(suite_for(exercise).params), fn.name,
                                overlaps.get(fn.name, [])))
            continue
        why = gradable(fn.name, region)
        if why:
            skipped[fn.name] = why
            continue
        from graders.properties.agreement import agreement_suite
        suite = agreement_suite(fn.name, fn.name, region)
        found.append(Target(fn, fn.name, {"kind": "agreement", "reference": fn.name,
                                          "region": region}, tuple(suite.params), fn.name,
                            overlaps.get(fn.name, [])))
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
    return Evaluator(files, reference=True)  # its toy runs train with the reference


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
    by_target: dict[str, list[tuple]] = {}
    for r in records:
        by_target.setdefault(r.target.name, probe_inputs(r.target, suites[r.target.name]))
    exercise_outputs = _existing_outputs(records, existing, by_target)

    def stopped(record: Record, why: str) -> None:
        record.dropped = f"not silent: stops the evaluator ({why})"

    _each_in_evaluators(records, lambda r: r.path,
                        lambda record, evaluator: _judge_mutant(record, evaluator, by_target,
                                                                exercise_outputs), stopped)
    _drop_twins(records)
    say(f"static stage: {sum(r.candidate for r in records)} of {len(records)} mutants run "
        "silently and behave differently from every exercise and from each other")


def _existing_outputs(records: list[Record], existing: list[Exercise],
                      by_target: dict[str, list[tuple]]) -> dict[str, list[tuple[str, list]]]:
    """What the existing exercises' own files (a learner's file, maybe: only in the
    evaluator) return on the grader's inputs, by reference function: [(exercise id, outputs)]."""
    existing_out: dict[str, list[tuple[str, Exercise]]] = {}
    for ex in existing:
        ref = reference_of(ex)
        if ref in by_target:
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
    return exercise_outputs


def _judge_mutant(record: Record, evaluator: Any, by_target: dict[str, list[tuple]],
                  exercise_outputs: dict[str, list[tuple[str, list]]]) -> None:
    """Drop `record` unless it runs silently on the region's real inputs and differs from
    every existing exercise on the grader's inputs."""
    from graders.evaluator import LearnerProblem
    try:
        outs = _calls(record, evaluator, by_target[record.target.name])
    except LearnerProblem as err:
        record.dropped = f"does not load: {err}"
        return
    record.behaviour = outs
    loud = _not_silent(record, outs)
    if loud:
        record.dropped = loud
        return
    for ex_id, ex_outs in exercise_outputs.get(record.target.name, []):
        if all(_same(a, b) for a, b in zip(outs, ex_outs, strict=True)):
            record.duplicate_of = ex_id
            record.dropped = f"duplicate of {ex_id} (same function, same outputs on the " \
                             "grader's inputs)"
            return


def _not_silent(record: Record, outs: list) -> str:
    """Why the mutant's outputs on the region's real calls give it away ('' when silent)."""
    import torch

    from graders.properties.agreement import real_calls
    from reference import diffusion as rd
    oracle = getattr(rd, record.target.name)
    for call, out in zip(real_calls(record.target.name), outs, strict=False):
        with torch.inference_mode(False):
            want = oracle(*[a.clone() if isinstance(a, torch.Tensor) else a for a in call.args])
        if out is None or not isinstance(out, torch.Tensor):
            return "not silent: raises or returns no tensor on the region's inputs"
        if out.shape != want.shape or out.dtype != want.dtype:
            return (f"not silent: returns {str(out.dtype)[6:]} {tuple(out.shape)} where the "
                    f"reference returns {str(want.dtype)[6:]} {tuple(want.shape)}")
        if not bool(torch.isfinite(out).all()):
            return "not silent: non-finite values on the region's inputs"
    return ""


def _drop_twins(records: list[Record]) -> None:
    """Of mutants that behave alike on the grader's inputs, keep the first."""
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
    from graders.authoring.evidence import hypothesis_run
    from graders.grading import Job, grade_files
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
    from graders.experiment import ARGV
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
    toys = _ToyRuns(workers)
    toys.run([(r, SEEDS[0]) for r in records if r.candidate])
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
        toys.run([(r, seed) for r in batch for seed in SEEDS[1:]])
        for r in batch:
            r.confirmed = r.candidate
        confirmed += sum(r.candidate for r in batch)
    say(f"toy stage, seeds {', '.join(map(str, SEEDS))}: {confirmed} mutants silent and "
        f"consequential at every seed" + (f"; {len(waiting)} more measured at seed "
                                          f"{SEEDS[0]} only" if waiting else ""))
    return toys.references


class _ToyRuns:
    """The toy runs of the toy stage, in `workers` evaluator children side by side; the
    reference's run at each seed is trained once (`references`: seed -> its ring metrics)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.references: dict[int, dict] = {}

    def run(self, tasks: list[tuple[Record, int]]) -> None:
        lanes = [tasks[i::self.workers] for i in range(self.workers)]
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            list(pool.map(self._lane, [lane for lane in lanes if lane]))

    def _lane(self, tasks: list[tuple[Record, int]]) -> None:
        from graders.evaluator import LearnerProblem, LearnerStopped
        pending = list(tasks)
        while pending:
            files = {r.path.name: r.path for r, _ in pending}
            with _evaluator(files) as evaluator:
                while pending:
                    record, seed = pending.pop(0)
                    if record.dropped:
                        continue
                    try:
                        self._one(record, seed, evaluator)
                    except LearnerProblem as err:
                        record.dropped = f"not silent: {err}"
                    except LearnerStopped as err:
                        record.dropped = f"not silent: the toy run was stopped ({err.message})"
                        break

    def _one(self, record: Record, seed: int, evaluator: Any) -> None:
        from graders.evaluator import toy_runs_with
        fn = evaluator.load(record.path.name, record.target.graded, record.target.params,
                            display=record.path.name)
        first = seed not in self.references  # the reference's toy at a seed is trained once
        runs = toy_runs_with(evaluator, fn, record.target.toy_target, toy_argv(seed),
                             seconds=RUN_LIMIT_S, with_reference=first)
        if first:
            ref = runs["reference"]
            if "error" in ref:
                raise DraftError(f"the reference's own toy run failed: {ref['error']}")
            self.references[seed] = ring_metrics(ref["samples"], ref["loss_first"],
                                                 ref["loss_last"])
        mine = runs["yours"]
        if "error" in mine:
            record.dropped = f"not silent: the toy run stops ({mine['error'][:80]})"
            return
        reference = self.references[seed]
        metrics = ring_metrics(mine["samples"], mine["loss_first"], mine["loss_last"])
        record.toy[seed] = {"reference": reference, "mutant": metrics}
        if not loss_falls(metrics):
            record.dropped = (f"not silent: the loss does not fall at seed {seed} "
                              f"({metrics['loss_first']:.3g} -> {metrics['loss_last']:.3g})")
        elif not consequential(reference, metrics):
            record.dropped = (f"not consequential at seed {seed} (ring_hit "
                              f"{metrics['ring_hit']:.2f} vs {reference['ring_hit']:.2f}, "
                              f"radial error {metrics['radius_error']} vs "
                              f"{reference['radius_error']})")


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


def rank(records: list[Record]) -> list[Record]:
    """Functions no exercise grades first (a draft of ex4's function would hand its learners
    a second copy of what they write there); then best teaching value first; among equal
    values, a function and an operator not yet chosen first, so that the first few
    candidates are not one bug in five spellings."""
    left = sorted(records, key=lambda r: r.key)
    out: list[Record] = []
    while left:
        def order(r: Record) -> tuple:
            same_fn = sum(o.target.name == r.target.name for o in out)
            same_op = sum(o.mutant.mutation.operator == r.mutant.mutation.operator for o in out)
            return (bool(r.target.overlaps), -r.teaching_value(), same_fn + same_op, r.key)
        best = min(left, key=order)
        out.append(best)
        left.remove(best)
    return out
