"""Evidence items 1-5 for a bug-hunt or completion exercise (see graders/authoring/evidence.py).

Everything is graded through the evaluator, as a learner's file is: the shipped stub, the
reference solution and every stored variant in exercises/solutions/EX/.
"""

from __future__ import annotations

import ast
import dataclasses
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from graders.authoring.evidence import (
    Check,
    Item,
    budget_of,
    hypothesis_run,
    metadata,
    run_checks,
    score,
    timed,
    unusable,
)
from graders.authoring.transaction import run_interruptibly
from graders.metadata import Exercise, MetadataError
from graders.metadata.files import decode_source, read_regular

MIN_VARIANTS = {"wrong": 3, "correct": 1}      # an empty kill matrix would prove nothing


@dataclasses.dataclass
class CodeContext:
    exercise: Exercise
    root: Path
    seeds: list[int]
    suite: Any
    variants: list
    stub: Any = None                     # the shipped stub's result (ci profile)
    outcomes: list = dataclasses.field(default_factory=list)   # one per variant (ci profile)
    seconds_per_seed: list[float] = dataclasses.field(default_factory=list)

    @property
    def folder(self) -> str:
        return f"exercises/solutions/{self.exercise.id}"

    @property
    def solution(self) -> Any:
        return next((v for v in self.variants if v.kind == "solution"), None)


def _stub_and_solution(ctx: CodeContext, item: Item) -> None:
    from graders.authoring.variants import grade_variants, outcome_of
    from graders.grading import grade
    exercise = ctx.exercise
    with hypothesis_run("ci"):
        ctx.stub = grade(exercise)
        ctx.outcomes = [outcome_of(v, r) for v, r in
                        zip(ctx.variants, grade_variants(ctx.variants, exercise), strict=True)]
    stub, solution = ctx.stub, ctx.solution
    item.saw(f"shipped stub: {stub.state_label}, {score(stub)} (ci profile)")
    if stub.passed:
        item.problem(f"the stub already passes: ship {exercise.relpath()} with the bug (or the "
                     "NotImplementedError) the exercise asks the learner to fix")
    sol = next((o for o in ctx.outcomes if solution and o.variant.name == solution.name), None)
    if sol is None:
        item.problem(f"add the reference solution as {ctx.folder}/solution.py with "
                     "VARIANT = {'expect': 'pass', 'kind': 'solution', ...}",
                     f"no {ctx.folder}/solution.py")
    else:
        item.saw(f"{ctx.folder}/{sol.variant.path.name}: {sol.result.state_label}, "
                 f"{score(sol.result)}")
        if not (sol.result.passed and sol.result.score == sol.result.max_score):
            item.problem(f"the reference solution must pass every check: python -m graders "
                         f"check {exercise.id} --impl {ctx.folder}/{sol.variant.path.name}")
    item.facts = {"stub": [stub.state, stub.score],
                  "solution": [sol.result.state, sol.result.score] if sol else None}


def _kill_matrix(ctx: CodeContext, item: Item) -> None:
    counts = {kind: sum(v.kind == kind for v in ctx.variants)
              for kind in ("solution", "correct", "wrong", "hostile")}
    item.saw(f"{len(ctx.variants)} variants in {ctx.folder}/: "
             + ", ".join(f"{n} {k}" for k, n in counts.items()))
    bad = [o for o in ctx.outcomes if not o.ok]
    for o in bad:
        item.problem(f"{o.variant.name}: make a check kill it (or fix its VARIANT declaration); "
                     f"python -m graders.authoring.variants {ctx.exercise.id} shows the matrix",
                     f"{o.variant.name} ({o.variant.kind}): {'; '.join(o.problems)}")
    for kind, least in MIN_VARIANTS.items():
        if counts[kind] < least:
            item.problem(f"store at least {least} {kind} variant(s) in {ctx.folder}/ "
                         f"(there are {counts[kind]}): an empty matrix proves nothing")
    if not bad:
        item.saw("every variant graded as it declares (ci profile, derandomized)")
    item.facts = sorted([o.variant.name, o.result.state, sorted(o.failed_checks)]
                        for o in ctx.outcomes)


def _stable(ctx: CodeContext, item: Item) -> None:
    """The same verdicts with the learner profile at several explicit seeds."""
    from graders.authoring.variants import grade_variants, outcome_of
    from graders.grading import grade
    item.saw(f"Hypothesis seeds {', '.join(map(str, ctx.seeds))} (learner profile): the stub "
             f"and {len(ctx.variants)} variants")
    per_seed: dict[int, dict[str, str]] = {}
    fix = ("the verdict depends on the examples drawn; add an explicit example that exposes it "
           "(Property.examples) or raise the check's share")
    for seed in ctx.seeds:
        with hypothesis_run("learner", seed):
            seen = {"(stub)": grade(ctx.exercise).state}
            if seen["(stub)"] != ctx.stub.state:
                item.problem(f"seed {seed}: {fix}", f"seed {seed}: the stub is "
                             f"{seen['(stub)']}, derandomized it is {ctx.stub.state}")
            results, seconds = timed(lambda: grade_variants(ctx.variants, ctx.exercise))
            ctx.seconds_per_seed.append(seconds)
            for variant, result in zip(ctx.variants, results, strict=True):
                outcome = outcome_of(variant, result)
                seen[variant.name] = result.state
                if not outcome.ok:
                    item.problem(f"seed {seed}: {fix}",
                                 f"seed {seed}: {variant.name}: {'; '.join(outcome.problems)}")
        per_seed[seed] = seen
    if item.ok:
        item.saw("every verdict is the same at every seed")
    item.facts = per_seed


def _stub_defines(exercise: Exercise, params: tuple[str, ...]) -> list[str]:
    """Problems with the stub's function: it must be defined and take the graded parameters,
    and a fingerprint in EXERCISE["stub"] must be this file's (else the stub, edited since,
    would earn credit for the checks its bug passes)."""
    try:
        source = decode_source(read_regular(exercise.path), str(exercise.path))
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, OSError, MetadataError) as err:
        return [f"the stub does not parse ({err})"]
    if exercise.stub:
        now = exercise.fingerprint(source)
        if now != exercise.stub:
            return [f"EXERCISE['stub'] is not this file's code fingerprint: the stub's code "
                    f"changed after it was taken; set it to {now!r}"]
    defs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == exercise.function]
    if not defs:
        return [f"the stub defines no top-level function {exercise.function}"]
    names = [a.arg for a in defs[0].args.args]
    if names[:len(params)] != list(params):
        return [f"the stub's {exercise.function}({', '.join(names)}) does not take the graded "
                f"parameters ({', '.join(params)})"]
    return []


def _metadata(ctx: CodeContext, item: Item) -> None:
    metadata(ctx.exercise, item, _stub_defines(ctx.exercise, ctx.suite.params))


def _check_seconds(root: Path, exercise: Exercise, impls: list[Path | None]
                   ) -> list[tuple[float, int, str]]:
    """CPU time of the learner's check as a learner runs it (a fresh process, learner
    profile): `python -m graders check EX [--impl FILE]`, one process per file, with its
    evaluator child counted. CPU seconds, not wall-clock: the same on an idle and on a busy
    machine, so the gate's verdict does not depend on what else runs. (seconds, exit code,
    stderr tail) per file."""
    env = {**os.environ, "HYPOTHESIS_PROFILE": "learner", "PYTHONDONTWRITEBYTECODE": "1"}

    def one(impl: Path | None) -> tuple[float, int, str]:
        cmd = [sys.executable, "-m", "graders", "--root", str(root), "check", exercise.id]
        cmd += ["--impl", str(impl)] if impl is not None else []
        proc = run_interruptibly(cmd, cwd=root, env=env, timeout=300.0)
        return proc.cpu_seconds, proc.returncode, proc.stderr[-500:]

    with ThreadPoolExecutor(max_workers=len(impls)) as pool:
        return list(pool.map(one, impls))


def _time_budget(ctx: CodeContext, item: Item) -> None:
    exercise, budget = ctx.exercise, budget_of(ctx.exercise)
    item.title = f"learner check within its time budget ({budget:g} s)"
    solution = ctx.solution
    runs = [("the stub", 1, None)] + ([("the solution", 0, solution.path)] if solution else [])
    timings = _check_seconds(ctx.root, exercise, [impl for _, _, impl in runs])
    for (label, want, _), (seconds, code, stderr) in zip(runs, timings, strict=True):
        item.saw(f"python -m graders check {exercise.id} on {label}: {seconds:.1f} s of CPU "
                 f"(exit {code})")
        if seconds > budget:
            item.problem(f"{label} took {seconds:.1f} CPU s > {budget:g} s: make the checks "
                         "cheaper (fewer or smaller cases) or set a larger "
                         "EXERCISE['check_budget_s'] if that is intended")
        if code != want:
            item.problem(f"{label}: exit code {code}, expected {want}: "
                         f"{stderr.strip() or 'see its report'}")
    if ctx.seconds_per_seed:
        item.saw(f"for comparison, not against the budget: grading all the variants at one "
                 f"seed took {max(ctx.seconds_per_seed):.1f} s at most")
    item.saw(f"budget {budget:g} s (EXERCISE['check_budget_s'] overrides it)")


CODE_CHECKS = (
    Check(1, "stub_and_solution", "stub fails, solution passes", _stub_and_solution),
    Check(2, "kill_matrix", "kill matrix: wrong variants fail, correct ones pass", _kill_matrix),
    Check(3, "stable", "stable across Hypothesis seeds", _stable),
    Check(4, "metadata", "prompt, hint and choices (or the graded function) present", _metadata),
    Check(5, "time_budget", "learner check within its time budget", _time_budget),
)


def code_evidence(exercise: Exercise, root: Path, seeds: list[int]) -> list[Item]:
    """Items 1-5 for a bughunt or completion exercise."""
    from graders.authoring.variants import find_variants, solutions_folder
    from graders.grading import GraderUnavailable, suite_for
    try:
        context = CodeContext(exercise, root, seeds, suite_for(exercise),
                              find_variants(exercise.id, solutions_folder(root)))
    except (GraderUnavailable, ValueError, MetadataError) as err:
        return unusable(CODE_CHECKS, exercise, str(err), "fix the grader or its variants first")
    return run_checks(CODE_CHECKS, context)
