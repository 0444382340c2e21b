"""Measuring mutants, the stages of `python -m graders draft bughunt` (bughunt.py beside this
file says what each stage keeps): what is mutated and how it is graded, one record per mutant,
the thresholds, the evaluators, the kill, the ranking. The static checks and duplicates are
static_checks.py, the toy runs at SEEDS toy_runs.py (both beside this file). Generated code
runs in the evaluator only."""

from __future__ import annotations

import contextlib
import dataclasses
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.authoring.draft.mutate import Mutant
from graders.authoring.draft.record import graded_functions, reference_of
from graders.authoring.draft.region import RegionFunction, region_functions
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
def evaluator_for(files: dict[str, Path]) -> Any:
    from graders.evaluator.process import Evaluator
    return Evaluator(files, reference=True)  # its toy runs train with the reference


def each_in_evaluators(items: list[Any], path_of: Callable[[Any], Path],
                        work: Callable[[Any, Any], None],
                        stopped: Callable[[Any, str], None]) -> None:
    """work(item, evaluator) for each item, one evaluator for all of them; an item that stops
    the evaluator (a hang, a crash) is reported through `stopped` and the rest get a fresh
    one."""
    from graders.evaluator.errors import LearnerStopped
    pending = list(items)
    while pending:
        files = {path_of(i).name: path_of(i) for i in pending}
        with evaluator_for(files) as evaluator:
            while pending:
                item = pending.pop(0)
                try:
                    work(item, evaluator)
                except LearnerStopped as err:
                    stopped(item, err.message)
                    break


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


# ---- the toy runs' configuration -------------------------------------------------------------
def toy_argv(seed: int) -> list[str]:
    from graders.experiment import ARGV
    argv = list(ARGV)
    if "--seed" in argv:
        i = argv.index("--seed")
        del argv[i:i + 2]
    return argv + ["--seed", str(seed)]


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
