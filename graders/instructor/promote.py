"""Evidence-gated promotion: `python -m graders promote EX [--dry-run] [--undo] [--seeds N]`.

An exercise moves from `exercises/suggested/` to `exercises/promoted/` only when every item of
its evidence holds:

1. the shipped stub fails and the reference solution passes;
2. the kill matrix: every stored variant is graded as it declares (bughunt, completion), or no
   measurement can make two choices hold at once (predict-then-run);
3. the verdicts are stable across seeds: Hypothesis seeds for the property graders, reference
   seeds for predict-then-run (where exactly one choice, the intended one, must hold at each);
4. prompt, hint (and choices, or the graded function) are present;
5. the learner's check stays within its time budget;
6. the page builds and `site_render check` passes with the exercise promoted.

Items 1-5 run on the suggested file as it is; their deterministic facts (no timings) make the
evidence digest recorded in the file's `PROMOTION` literal. Item 6 runs on the promoted tree:
a scratch overlay for `--dry-run`, the real, staged tree otherwise. The move itself is staged
(`git mv` plus the rewritten file inside a git checkout), checked, then committed in one
`git commit` of exactly those two paths; a journal (`exercises/.promotion-journal.json`) holds
the original bytes and index entry until then, so a failure, Ctrl-C, SIGTERM or even a kill
(recovered on the next run) leaves the tree as it was. Other people's staged or unstaged
changes are never touched.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import datetime as dt
import hashlib
import io
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graders.metadata import (
    ROOT,
    Exercise,
    ExerciseNotFound,
    MetadataError,
    get_exercise,
    read_literal,
    set_literal,
)

DEFAULT_SEEDS = {"bughunt": 3, "completion": 3, "predict": 5}
MIN_SEEDS = 2
MIN_VARIANTS = {"wrong": 3, "correct": 1}      # an empty kill matrix would prove nothing
CHECK_BUDGET_S = {"bughunt": 10.0, "completion": 10.0, "predict": 60.0}
JOURNAL = "exercises/.promotion-journal.json"
TRAILER = "Z2R-Promotion"
PAGE_TIMEOUT_S = 300.0
GIT_TIMEOUT_S = 120.0

Say = Callable[[str], None]


class PromoteError(Exception):
    """Bad usage or a broken environment (exit 2); the message says what to do."""


# ---- evidence --------------------------------------------------------------------------------
@dataclasses.dataclass
class Item:
    """One evidence item: holds or not, what was seen, what to do when it does not hold."""
    number: int
    key: str
    title: str
    ok: bool
    details: list[str] = dataclasses.field(default_factory=list)
    fixes: list[str] = dataclasses.field(default_factory=list)
    facts: Any = None          # deterministic data for the digest (never timings)
    seconds: float = 0.0

    def lines(self) -> list[str]:
        mark = "[ok]  " if self.ok else "[FAIL]"
        out = [f"{mark} {self.number}. {self.title}"]
        out += [f"         {line}" for line in self.details]
        if not self.ok:
            out += [f"         what to do: {fix}" for fix in self.fixes or
                    ["see the lines above"]]
        return out


@dataclasses.dataclass
class Evidence:
    exercise: Exercise
    source: str                 # repo-relative path of the file the evidence is about
    source_sha256: str
    identity: dict              # sha256 of graders, variants and reference at gathering time
    seeds: list[int]
    items: list[Item]

    @property
    def ok(self) -> bool:
        return all(item.ok for item in self.items)

    @property
    def failed(self) -> list[Item]:
        return [item for item in self.items if not item.ok]

    def digest(self) -> str:
        """sha256 over what the gate established (items 1-5, identities; no timings)."""
        body = {"exercise": self.exercise.id, "source_sha256": self.source_sha256,
                "identity": self.identity, "seeds": self.seeds,
                "items": [{"key": i.key, "ok": i.ok, "facts": i.facts} for i in self.items
                          if i.key != "page"]}
        blob = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def report(self) -> str:
        ex = self.exercise
        lines = [f"Promotion evidence for {ex.id} ({ex.kind}) — {ex.title}",
                 f"  file: {self.source} (sha256 {self.source_sha256[:12]})",
                 "  " + ", ".join(f"{k} {v[:12]}" for k, v in self.identity.items()), ""]
        for item in self.items:
            lines += item.lines()
        lines += ["", f"Evidence digest: sha256:{self.digest()} (items 1-5; timings excluded)"]
        return "\n".join(lines)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _tree_sha256(base: Path, patterns: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for path in sorted({p for pattern in patterns for p in base.glob(pattern) if p.is_file()}):
        digest.update(path.relative_to(base).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def identity(root: Path, exercise_id: str) -> dict:
    """What the evidence was measured with: the graders, the exercise's variants (when it has
    any) and the reference program."""
    found = {"graders": _tree_sha256(root / "graders", ("*.py",))}
    variants = root / "graders" / "variants" / exercise_id
    if variants.is_dir():
        found["variants"] = _tree_sha256(variants, ("*.py", "*.py.txt"))
    found["reference"] = _tree_sha256(root / "reference", ("diffusion.py",))
    return found


@contextlib.contextmanager
def hypothesis_run(profile: str, seed: int | None = None) -> Iterator[None]:
    """Grade under a Hypothesis profile; with `seed`, every property draws from that seed (the
    mechanism behind pytest's --hypothesis-seed; derandomized profiles ignore it)."""
    import hypothesis.core

    from graders.profiles import ENV_VAR
    old_env, old_seed = os.environ.get(ENV_VAR), hypothesis.core.global_force_seed
    os.environ[ENV_VAR] = profile
    hypothesis.core.global_force_seed = seed
    try:
        yield
    finally:
        hypothesis.core.global_force_seed = old_seed
        if old_env is None:
            os.environ.pop(ENV_VAR, None)
        else:
            os.environ[ENV_VAR] = old_env


def _score(result: Any) -> str:
    return f"{result.score:g}/{result.max_score:g}"


def _cpu_seconds() -> float:
    """CPU time of this process and of every child it has waited for (the toy runs, the
    evaluators): unlike wall-clock time, the same on an idle and on a busy machine."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """fn's value and the CPU seconds it took (see _cpu_seconds)."""
    start = _cpu_seconds()
    value = fn()
    return value, _cpu_seconds() - start


def _metadata_item(exercise: Exercise, number: int, extra: list[str]) -> Item:
    meta, problems = exercise.meta, list(extra)
    for key in ("prompt", "hint"):
        if not str(meta.get(key, "")).strip():
            problems.append(f"EXERCISE[{key!r}] is empty: write it")
    reflection = exercise.reflection
    if reflection is not None and not reflection.get("question", "").strip():
        problems.append("EXERCISE['reflection']['question'] is empty")
    details = [f"prompt {len(meta.get('prompt', ''))} characters, hint "
               f"{len(meta.get('hint', ''))} characters"]
    if exercise.choices:
        details.append(f"choices {', '.join(exercise.choices)}")
    if exercise.function:
        details.append(f"graded function {exercise.function}")
    return Item(number, "metadata", "prompt, hint and choices (or the graded function) present",
                not problems, details + problems,
                [f"edit the EXERCISE literal of {exercise.relpath()}: {p}" for p in problems],
                facts={"problems": problems})


def _unusable(exercise: Exercise, titles: tuple[str, str, str], why: str, fix: str,
              unmeasured: str) -> list[Item]:
    """The checklist when the exercise cannot be graded at all: items 1-3 fail with `why`,
    the metadata is still read, the time budget is not measured."""
    keys = ("stub_and_solution", "kill_matrix", "stable")
    return [Item(n, key, title, False, [why], [fix])
            for n, key, title in zip((1, 2, 3), keys, titles, strict=True)] + [
        _metadata_item(exercise, 4, []),
        Item(5, "time_budget", "learner check within its time budget", False, [unmeasured])]


def _stub_defines(exercise: Exercise, params: tuple[str, ...]) -> list[str]:
    """Problems with the stub's function: it must be defined and take the graded parameters."""
    import ast
    try:
        tree = ast.parse(exercise.path.read_text(encoding="utf-8"))
    except (SyntaxError, OSError, UnicodeDecodeError) as err:
        return [f"the stub does not parse ({err})"]
    defs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == exercise.function]
    if not defs:
        return [f"the stub defines no top-level function {exercise.function}"]
    names = [a.arg for a in defs[0].args.args]
    if names[:len(params)] != list(params):
        return [f"the stub's {exercise.function}({', '.join(names)}) does not take the graded "
                f"parameters ({', '.join(params)})"]
    return []


def _check_seconds(root: Path, exercise: Exercise, impls: list[Path | None]
                   ) -> list[tuple[float, int, str]]:
    """CPU time of the learner's check as a learner runs it (a fresh process, learner
    profile): `python -m graders check EX [--impl FILE]`, one process per file, with its
    evaluator child counted. CPU seconds, not wall-clock: the same on an idle and on a busy
    machine, so the gate's verdict does not depend on what else runs. (seconds, exit code,
    stderr tail) per file."""
    env = {**os.environ, "HYPOTHESIS_PROFILE": "learner", "PYTHONDONTWRITEBYTECODE": "1"}
    from concurrent.futures import ThreadPoolExecutor

    def one(impl: Path | None) -> tuple[float, int, str]:
        cmd = [sys.executable, "-m", "graders", "--root", str(root), "check", exercise.id]
        cmd += ["--impl", str(impl)] if impl is not None else []
        proc = run_interruptibly(cmd, cwd=root, env=env, timeout=300.0)
        return proc.cpu_seconds, proc.returncode, proc.stderr[-500:]

    with ThreadPoolExecutor(max_workers=len(impls)) as pool:
        return list(pool.map(one, impls))


def code_evidence(exercise: Exercise, root: Path, seeds: list[int]) -> list[Item]:
    """Items 1-5 for a bughunt or completion exercise."""
    from graders.grading import GraderUnavailable, grade, suite_for
    from graders.variants import find_variants, outcome_of
    folder = root / "graders" / "variants"
    rel_folder = f"graders/variants/{exercise.id}"
    try:
        suite = suite_for(exercise)
        variants = find_variants(exercise.id, folder)
    except (GraderUnavailable, ValueError, MetadataError) as err:
        return _unusable(exercise, ("stub fails, solution passes", "kill matrix",
                                    "stable across seeds"),
                         str(err), "fix the grader or its variants first",
                         "not measured: the grader is unusable")
    solution = next((v for v in variants if v.kind == "solution"), None)

    # 1 and 2: the stub, then every variant (the solution among them), through the evaluator.
    from graders.variants import grade_variants
    with hypothesis_run("ci"):
        stub = grade(exercise)
        outcomes = [outcome_of(v, r) for v, r in zip(variants, grade_variants(variants, exercise),
                                                   strict=True)]
    by_name = {o.variant.name: o for o in outcomes}
    sol = by_name.get(solution.name) if solution else None
    details = [f"shipped stub: {stub.state_label}, {_score(stub)} (ci profile)"]
    fixes = []
    if stub.passed:
        fixes.append(f"the stub already passes: ship {exercise.relpath()} with the bug (or the "
                     "NotImplementedError) the exercise asks the learner to fix")
    if sol is None:
        details.append(f"no {rel_folder}/solution.py")
        fixes.append(f"add the reference solution as {rel_folder}/solution.py with "
                     "VARIANT = {'expect': 'pass', 'kind': 'solution', ...}")
    else:
        details.append(f"{rel_folder}/{sol.variant.path.name}: {sol.result.state_label}, "
                       f"{_score(sol.result)}")
        if not (sol.result.passed and sol.result.score == sol.result.max_score):
            fixes.append(f"the reference solution must pass every check: python -m graders "
                         f"check {exercise.id} --impl {rel_folder}/{sol.variant.path.name}")
    item1 = Item(1, "stub_and_solution", "stub fails, solution passes", not fixes, details,
                 fixes, facts={"stub": [stub.state, stub.score],
                               "solution": [sol.result.state, sol.result.score] if sol else None})

    counts = {kind: sum(v.kind == kind for v in variants)
              for kind in ("solution", "correct", "wrong", "hostile")}
    bad = [o for o in outcomes if not o.ok]
    details = [f"{len(variants)} variants in {rel_folder}/: "
               + ", ".join(f"{n} {k}" for k, n in counts.items())]
    details += [f"{o.variant.name} ({o.variant.kind}): {'; '.join(o.problems)}" for o in bad]
    fixes = [f"{o.variant.name}: make a check kill it (or fix its VARIANT declaration); "
             f"python -m graders.variants {exercise.id} shows the matrix" for o in bad]
    for kind, least in MIN_VARIANTS.items():
        if counts[kind] < least:
            fixes.append(f"store at least {least} {kind} variant(s) in {rel_folder}/ "
                         f"(there are {counts[kind]}): an empty matrix proves nothing")
    if not bad:
        details.append("every variant graded as it declares (ci profile, derandomized)")
    item2 = Item(2, "kill_matrix", "kill matrix: wrong variants fail, correct ones pass",
                 not fixes, details, fixes,
                 facts=sorted([o.variant.name, o.result.state, sorted(o.failed_checks)]
                              for o in outcomes))

    # 3: the same verdicts with the learner profile at several explicit seeds.
    per_seed: dict[int, dict[str, str]] = {}
    flips: list[str] = []
    solution_seconds: list[float] = []
    for seed in seeds:
        with hypothesis_run("learner", seed):
            seen = {"(stub)": grade(exercise).state}
            if seen["(stub)"] != stub.state:
                flips.append(f"seed {seed}: the stub is {seen['(stub)']}, derandomized it is "
                             f"{stub.state}")
            results, seconds = _timed(lambda: grade_variants(variants, exercise))
            solution_seconds.append(seconds)
            for variant, result in zip(variants, results, strict=True):
                outcome = outcome_of(variant, result)
                seen[variant.name] = result.state
                if not outcome.ok:
                    flips.append(f"seed {seed}: {variant.name}: {'; '.join(outcome.problems)}")
        per_seed[seed] = seen
    details = [f"Hypothesis seeds {', '.join(map(str, seeds))} (learner profile): the stub and "
               f"{len(variants)} variants"]
    details += flips or ["every verdict is the same at every seed"]
    item3 = Item(3, "stable", "stable across Hypothesis seeds", not flips, details,
                 [f"{f.split(': ', 1)[0]}: the verdict depends on the examples drawn; add an "
                  "explicit example that exposes it (Property.examples) or raise the check's "
                  "share" for f in flips], facts=per_seed)

    # 4: metadata, and a stub that defines the graded function.
    item4 = _metadata_item(exercise, 4, _stub_defines(exercise, suite.params))

    # 5: the learner's check, timed as the learner runs it.
    budget = float(exercise.meta.get("check_budget_s", CHECK_BUDGET_S[exercise.kind]))
    timed = _check_seconds(root, exercise, [None] + ([solution.path] if solution else []))
    runs = [(label, s, code, want) for (label, want), (s, code, _) in
            zip((("the stub", 1), ("the solution", 0)), timed, strict=False)]
    errors = {label: err for (label, _), (_, _, err) in
              zip((("the stub", 1), ("the solution", 0)), timed, strict=False)}
    slow = [(label, s) for label, s, _, _ in runs if s > budget]
    odd = [f"{label}: exit code {code}, expected {want}" for label, _, code, want in runs
           if code != want]
    details = [f"python -m graders check {exercise.id} on {label}: {s:.1f} s of CPU "
               f"(exit {code})"
               for label, s, code, _ in runs]
    if solution_seconds:
        details.append(f"grading all variants at one seed: {max(solution_seconds):.1f} s at most")
    details += [f"budget {budget:g} s (EXERCISE['check_budget_s'] overrides it)"] + odd
    fixes = [f"{label} took {s:.1f} CPU s > {budget:g} s: make the checks cheaper (fewer or "
             "smaller cases) or set a larger EXERCISE['check_budget_s'] if that is intended"
             for label, s in slow]
    fixes += [f"{o}: {errors[o.split(':')[0]].strip() or 'see its report'}" for o in odd]
    item5 = Item(5, "time_budget", f"learner check within its time budget ({budget:g} s)",
                 not fixes, details, fixes, facts=None)
    return [item1, item2, item3, item4, item5]


def predict_evidence(exercise: Exercise, seeds: list[int], work: Path) -> list[Item]:
    """Items 1-5 for a predict-then-run exercise."""
    from graders.predict import ExerciseDefinitionError, grade_predict, load_exercise, predict
    from graders.predict.authoring import (
        RunProblem,
        explanation,
        false_claims,
        intended_choices,
        outcome_of,
        overlapping_choices,
        reference_outcomes,
    )
    from graders.predict.runs import REQUIRED_METRICS
    try:
        ex = load_exercise(exercise)
    except (ExerciseDefinitionError, MetadataError, OSError) as err:
        return _unusable(exercise, ("stub fails, solution passes", "choices exclusive",
                                    "one intended outcome at every seed"),
                         str(err), "fix the exercise file first", "not measured")
    intended = intended_choices(ex)
    letter = intended[0] if len(intended) == 1 else None
    meta_problems = []
    if len(intended) != 1:
        meta_problems.append(f"the answer hash matches {len(intended)} choices "
                             f"({', '.join(intended) or 'none'}); regenerate it with "
                             f"python -m graders.predict.keys {ex.id} CHOICE FILE")
    elif not explanation(ex, letter):
        meta_problems.append("the sealed explanation does not open with the intended choice")
    unknown = sorted({run for _, run, key in ex.numbers if run not in ex.runs}
                     | {key for _, _, key in ex.numbers if key not in REQUIRED_METRICS})
    if unknown:
        meta_problems.append(f"NUMBERS name runs or metrics the runs do not have: {unknown}")

    # 1: before a prediction the check is not complete; the intended prediction, settled by a
    # real run, is (the learner's own commands, in private folders).
    state, outputs = work / "state", work / "outputs"
    before = grade_predict(ex, run=False, state_root=state, outputs_root=outputs)
    details = [f"before any prediction: {before.state_label}, {_score(before)}"]
    fixes = []
    if before.passed or before.score:
        fixes.append("a check without a prediction must not complete the exercise")
    check = None
    check_seconds = 0.0
    if letter is None:
        details.append("the intended choice is unknown (see 4.): no run made")
        fixes.append("fix the answer key (item 4), then promote again")
    else:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = predict(ex, letter, state_root=state, outputs_root=outputs)
        if code != 0:
            fixes.append(f"python -m graders predict {ex.id} {letter} failed (exit {code})")
        else:
            check, check_seconds = _timed(lambda: grade_predict(
                ex, run=True, state_root=state, outputs_root=outputs))
            extra = check.extra_data
            details.append(f"predicted the intended choice, then checked: {check.state_label}, "
                           f"{_score(check)}, outcome {extra.get('outcome')}")
            if check.state != "checked":
                fixes.append(f"the check did not settle the prediction: "
                             f"{check.message.splitlines()[0] if check.message else check.state}")
            elif extra.get("outcome") != letter or "Why:" not in check.message:
                fixes.append("the reference run does not produce the intended outcome (see 3.)")
    item1 = Item(1, "stub_and_solution", "stub fails, solution passes (predict, then check)",
                 not fixes, details, fixes,
                 facts={"before": before.state, "check": check.state if check else None,
                        "outcome": check.extra_data.get("outcome") if check else None})

    # 2: no measurement makes two choices hold.
    overlap = overlapping_choices(ex)
    if overlap is None:
        item2 = Item(2, "kill_matrix", "choices exclusive (the kill matrix of a predict "
                     "exercise)", True, ["no stored implementations to kill; instead, a "
                                         "derandomized search of measurements found none on "
                                         "which two choices hold"], facts=None)
    else:
        metrics, holding = overlap
        shown = {run: {k: round(v, 3) for k, v in m.items()} for run, m in metrics.items()}
        item2 = Item(2, "kill_matrix", "choices exclusive", False,
                     [f"choices {', '.join(holding)} all hold on {shown}"],
                     [f"make the PREDICATES of {exercise.relpath()} disjoint (leave a gap "
                      "between them rather than overlap)"], facts={"overlap": holding})

    # 3: exactly one choice, the intended one, at every seed of the reference.
    outcomes = []
    problems: list[str] = []
    if check is not None and check.state == "checked":
        metrics = {}
        for name in ex.runs:
            metrics[name] = json.loads((outputs / ex.id / name / "metrics.json").read_text())
        outcomes.append(outcome_of(ex, seeds[0], metrics))
        rest = seeds[1:]
    else:
        rest = seeds
    try:
        outcomes += reference_outcomes(ex, rest, work / "seeds")
    except RunProblem as err:
        problems.append(f"the reference failed: {err}")
    details = [f"reference seeds {', '.join(map(str, seeds))}:"]
    def label(key: str) -> str:  # "run.metric"; the run name only matters with several runs
        return key.split(".", 1)[1] if len(ex.runs) == 1 else key

    for o in outcomes:
        numbers = ", ".join(f"{label(k)} {v:.3g}" if isinstance(v, float) else
                            f"{label(k)} {v}" for k, v in o.numbers(ex).items())
        details.append(f"  seed {o.seed}: holding {', '.join(o.holding) or 'none'} ({numbers})")
        if len(o.holding) != 1:
            problems.append(f"seed {o.seed}: {len(o.holding)} choices hold "
                            f"({', '.join(o.holding) or 'none'}): ambiguous")
        elif letter is not None and o.outcome != letter:
            problems.append(f"seed {o.seed}: {o.outcome} holds, not the intended choice")
        elif letter is not None and false_claims(ex, letter, o.metrics):
            problems.append(f"seed {o.seed}: choice {letter}'s text says "
                            f"{'; '.join(false_claims(ex, letter, o.metrics))}, which the run "
                            "contradicts")
    item3 = Item(3, "stable", "exactly one choice, the intended one, at every seed",
                 not problems and len(outcomes) == len(seeds), details + problems,
                 [f"{p}: adjust the predicates or the exercise configuration so the reference "
                  "lands in exactly one choice at every seed" for p in problems],
                 facts=[[o.seed, o.holding] for o in outcomes])

    item4 = _metadata_item(exercise, 4, meta_problems)

    budget = float(exercise.meta.get("check_budget_s", CHECK_BUDGET_S["predict"]))
    if check is None:
        item5 = Item(5, "time_budget", f"learner check within its time budget ({budget:g} s)",
                     False, ["not measured: the check did not run"], ["see item 1"])
    else:
        ok = check_seconds <= budget
        item5 = Item(5, "time_budget", f"learner check within its time budget ({budget:g} s)",
                     ok, [f"python -m graders check {ex.id} (runs the toy): "
                          f"{check_seconds:.1f} s of CPU"],
                     [] if ok else [f"the check took {check_seconds:.1f} CPU s: keep the runs "
                                    "--toy-only and small, or set EXERCISE['check_budget_s']"])
    return [item1, item2, item3, item4, item5]


def _check_seeds(count: int) -> None:
    if count < MIN_SEEDS:
        raise PromoteError(f"--seeds must be at least {MIN_SEEDS} (several seeds, or "
                           "stability is not shown)")


def gather_evidence(exercise: Exercise, root: Path, seeds: int | None = None) -> Evidence:
    """Items 1-5 of the gate, on the exercise file as it is (changes nothing in the tree)."""
    count = seeds if seeds is not None else DEFAULT_SEEDS[exercise.kind]
    _check_seeds(count)
    source = exercise.path.read_bytes()
    ident = identity(root, exercise.id)
    with tempfile.TemporaryDirectory(prefix="z2r-promote-") as tmp:
        if exercise.kind == "predict":
            from graders.predict import load_exercise
            from graders.predict.authoring import base_seed
            try:
                first = base_seed(load_exercise(exercise))
            except Exception:  # reported by the items themselves
                first = 0
            seed_list = list(range(first, first + count))
            items = predict_evidence(exercise, seed_list, Path(tmp))
        else:
            seed_list = list(range(1, count + 1))
            items = code_evidence(exercise, root, seed_list)
    return Evidence(exercise, exercise.relpath(root), sha256_bytes(source), ident, seed_list,
                    items)


# ---- the page item ---------------------------------------------------------------------------
def run_interruptibly(cmd: list[str], *, cwd: Path, env: dict | None = None,
                      timeout: float) -> subprocess.CompletedProcess:
    """subprocess.run in its own session (a Ctrl-C reaches us, not it), polled so a deferred
    signal stops it at once; the child is killed on any way out."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + timeout
        cpu = 0.0
        try:
            while proc.returncode is None:
                _signals.check()
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:  # its CPU time includes every process it waited for (its evaluator)
                    proc.returncode = os.waitstatus_to_exitcode(status)
                    cpu = usage.ru_utime + usage.ru_stime
                    break
                if time.monotonic() > deadline:
                    raise subprocess.TimeoutExpired(cmd, timeout)
                time.sleep(0.02)
        finally:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        out.seek(0)
        err.seek(0)
        done = subprocess.CompletedProcess(cmd, proc.returncode,
                                           out.read().decode("utf-8", "replace"),
                                           err.read().decode("utf-8", "replace"))
        done.cpu_seconds = cpu  # type: ignore[attr-defined]
        return done


def page_item(tree: Path, exercise_id: str, rel: str, status: str, number: int = 6) -> Item:
    """Build the page and run the drift checks on `tree`, where the exercise file is `rel`;
    the page must show the exercise with `status`, and `pytest -k EX` must collect it there."""
    py = sys.executable
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    details, fixes = [], []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="z2r-page-") as out:
        built = run_interruptibly([py, "-m", "site_render", "--root", str(tree), "build",
                                   "--out", out], cwd=tree, env=env, timeout=PAGE_TIMEOUT_S)
        html_path = Path(out) / "index.html"
        if built.returncode != 0 or not html_path.is_file():
            details.append(f"site_render build: exit {built.returncode}")
            fixes.append(f"the page does not build: {built.stderr.strip()[-800:]}")
        else:
            html = html_path.read_text(encoding="utf-8")
            tag = re.search(rf'<article\b[^>]*\bid="exercise-{re.escape(exercise_id)}"[^>]*>',
                            html)
            shown = re.search(r'class="([^"]*)"', tag.group(0)).group(1).split() if tag else []
            details.append(f"site_render build: ok, {exercise_id} shown as "
                           f"{status if status in shown else 'missing or ' + ' '.join(shown)}")
            if status not in shown:
                fixes.append(f"the page does not show {exercise_id} as {status}: check "
                             "chapter/chapter.toml [exercises] order and the exercise reader")
            warnings = [w for w in built.stderr.splitlines() if w.startswith("warning:")]
            if warnings:
                details.append(f"build: {len(warnings)} drift warning(s) in the page banner")
    checked = run_interruptibly([py, "-m", "site_render", "--root", str(tree), "check"],
                                cwd=tree, env=env, timeout=PAGE_TIMEOUT_S)
    details.append(f"site_render check: exit {checked.returncode}")
    if checked.returncode != 0:
        problems = [p for p in checked.stderr.strip().splitlines()
                    if not p.startswith("site_render check:")]
        details += [f"  {_clip(p, 160)}" for p in problems[:4]]
        if len(problems) > 4:
            details.append(f"  ... and {len(problems) - 4} more")
        fixes.append(f"fix the drift site_render check reports ({len(problems)} problem(s); "
                     "python -m site_render check lists them all), then promote again")
    collected = run_interruptibly([py, "-m", "pytest", "--collect-only", "-q", "-k", exercise_id],
                                  cwd=tree, env=env, timeout=PAGE_TIMEOUT_S)
    nodes = [line.strip() for line in collected.stdout.splitlines() if "::" in line]
    want = f"{rel}::{exercise_id}"
    details.append(f"pytest -k {exercise_id} collects: {', '.join(nodes) or 'nothing'}")
    if nodes != [want]:
        fixes.append(f"pytest -k {exercise_id} must collect exactly {want}: "
                     f"{collected.stdout.strip()[-400:] or collected.stderr.strip()[-400:]}")
    return Item(number, "page", f"page builds, site_render check passes, learners reach "
                f"{rel}", not fixes, details, fixes, seconds=time.perf_counter() - start)


def _clip(text: str, width: int) -> str:
    return text if len(text) <= width else text[:width - 1] + "…"


def overlay(root: Path, tmp: Path, src_rel: str, dest_rel: str, content: bytes) -> Path:
    """A scratch tree that is `root` with one exercise moved: every top-level entry but
    exercises/ is a symlink to the real one, exercises/ is a copy with the move applied."""
    tree = tmp / "tree"
    tree.mkdir()
    for entry in root.iterdir():
        if entry.name not in ("exercises", ".git"):
            (tree / entry.name).symlink_to(entry)
    shutil.copytree(root / "exercises", tree / "exercises",
                    ignore=shutil.ignore_patterns("__pycache__", ".promotion-journal.json*"))
    (tree / src_rel).unlink()
    (tree / dest_rel).parent.mkdir(parents=True, exist_ok=True)
    (tree / dest_rel).write_bytes(content)
    return tree


# ---- signals: deferred while the tree is changing --------------------------------------------
class _Signals:
    """While active, SIGINT/SIGTERM/SIGHUP are recorded, not acted on; `check()` raises
    KeyboardInterrupt at the next safe point (between steps, never inside a git command)."""

    NAMES = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self.pending: int | None = None
        self.saved: dict[int, Any] = {}
        self.shield = 0

    @contextlib.contextmanager
    def shielded(self) -> Iterator[None]:
        """No KeyboardInterrupt from check() inside (a git command, a rollback): the signal
        stays pending for the next safe point."""
        self.shield += 1
        try:
            yield
        finally:
            self.shield -= 1

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self.pending = None
        for name in self.NAMES:
            number = getattr(signal, name)
            self.saved[number] = signal.signal(number, self._record)
        try:
            yield
        finally:
            for number, handler in self.saved.items():
                signal.signal(number, handler)
            self.saved.clear()

    def _record(self, signum: int, frame: Any) -> None:
        self.pending = signum

    def check(self) -> None:
        if self.pending is not None and not self.shield:
            signum, self.pending = self.pending, None
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


_signals = _Signals()


def _checkpoint(step: str) -> None:
    """A safe point between two steps of a move (tests interrupt the move here)."""
    _signals.check()


# ---- git and the journal ---------------------------------------------------------------------
def _git(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "GIT_TERMINAL_PROMPT": "0"}
    with _signals.shielded():  # a git command killed half-way would leave index.lock behind
        for _attempt in range(20):
            proc = run_interruptibly(["git", *args], cwd=root, env=env, timeout=GIT_TIMEOUT_S)
            if proc.returncode == 0 or "index.lock" not in proc.stderr:
                break
            time.sleep(0.25)  # someone else's git is writing the index: wait, never remove it
    if check and proc.returncode != 0:
        raise PromoteError(f"git {' '.join(args)} failed: {proc.stderr.strip()}")
    return proc


def in_git_checkout(root: Path) -> bool:
    if shutil.which("git") is None:
        return False
    try:
        proc = _git(root, "rev-parse", "--show-toplevel", check=False)
    except OSError:
        return False
    return proc.returncode == 0 and Path(proc.stdout.strip()).resolve() == root.resolve()


def _index_entry(root: Path, rel: str) -> str | None:
    """'mode,sha' of the path's index entry (None when untracked); refuses a conflicted one."""
    lines = _git(root, "ls-files", "-s", "--", rel).stdout.splitlines()
    if not lines:
        return None
    fields = lines[0].split("\t")[0].split()
    if len(lines) > 1 or fields[2] != "0":
        raise PromoteError(f"{rel} has merge conflicts in the git index: resolve them first")
    return f"{fields[0]},{fields[1]}"


def _head(root: Path) -> str | None:
    proc = _git(root, "rev-parse", "-q", "--verify", "HEAD", check=False)
    return proc.stdout.strip() or None


def _write_atomic(path: Path, data: bytes, mode: int | None = None) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(data)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@dataclasses.dataclass
class Move:
    """One exercise file moving between folders, with what is needed to undo it exactly."""
    op: str                  # "promote" or "undo"
    exercise: str
    src: str                 # repo-relative
    dest: str
    src_b64: str             # the original bytes
    src_mode: int
    index: str | None        # the source's index entry before ("mode,sha"), None if untracked
    head: str | None
    made_dir: bool           # the destination folder did not exist
    git: bool
    pid: int = dataclasses.field(default_factory=os.getpid)

    @property
    def original(self) -> bytes:
        return base64.b64decode(self.src_b64)


def _journal_path(root: Path) -> Path:
    return root / JOURNAL


def _write_journal(root: Path, move: Move) -> None:
    """Written whole to a temporary file, then linked into place: the link fails when a journal
    exists, so it is also the lock against a second promotion at the same time."""
    path = _journal_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(dataclasses.asdict(move), f)
            f.flush()
            os.fsync(f.fileno())
        os.link(tmp, path)
    except FileExistsError:
        raise PromoteError(f"{JOURNAL} appeared meanwhile: another promotion is running") from None
    finally:
        tmp.unlink(missing_ok=True)


def _rollback(root: Path, move: Move) -> None:
    """Put the source back byte for byte, with its index entry, and remove the destination.
    The journal goes last: a rollback cut short is finished by the next run."""
    with _signals.shielded():
        _restore(root, move)


def _restore(root: Path, move: Move) -> None:
    src, dest = root / move.src, root / move.dest
    if not (src.is_file() and src.read_bytes() == move.original
            and src.stat().st_mode & 0o7777 == move.src_mode):
        _write_atomic(src, move.original, move.src_mode)
    if dest.exists() or dest.is_symlink():
        dest.unlink()
    if move.made_dir and dest.parent.is_dir() and not any(dest.parent.iterdir()):
        dest.parent.rmdir()
    if move.git:
        _git(root, "update-index", "--force-remove", "--", move.dest)
        if move.index:
            _git(root, "update-index", "--add", "--cacheinfo", f"{move.index},{move.src}")
        else:
            _git(root, "update-index", "--force-remove", "--", move.src)
    _journal_path(root).unlink(missing_ok=True)


def _committed(root: Path, move: Move) -> bool:
    """Whether a commit since the journal was written carries this move's trailer."""
    head = _head(root)
    if not move.git or head is None or head == move.head:
        return False
    span = f"{move.head}..HEAD" if move.head else "HEAD"
    log = _git(root, "log", "--format=%B%x00", span, check=False).stdout
    return f"{TRAILER}: {move.op} {move.exercise}" in log


def recover(root: Path, say: Say) -> None:
    """Finish or undo a move that was cut short (a killed process), from its journal."""
    path = _journal_path(root)
    if not path.exists():
        return
    try:
        move = Move(**json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError) as err:
        raise PromoteError(f"{JOURNAL} is unreadable ({err}); inspect it, restore the "
                           "exercise file by hand, then delete it") from None
    with contextlib.suppress(ProcessLookupError, PermissionError):
        if move.pid != os.getpid():
            os.kill(move.pid, 0)
            raise PromoteError(f"another promotion (process {move.pid}) is running; wait for "
                               f"it (or, if that process is gone, delete {JOURNAL})")
    if _committed(root, move):
        path.unlink()
        say(f"An earlier {move.op} of {move.exercise} had completed (its commit is there); "
            f"removed its journal.")
        return
    _rollback(root, move)
    say(f"An earlier {move.op} of {move.exercise} was interrupted: {move.src} is back as it "
        f"was and {move.dest} is gone.")


def _commit_message(move: Move, title: str, body: str) -> str:
    verb = "Promote" if move.op == "promote" else "Return to suggested:"
    return f"{verb} {move.exercise} ({title})\n\n{body}\n\n{TRAILER}: {move.op} {move.exercise}\n"


def apply_move(root: Path, move: Move, content: bytes, check: Callable[[], Item],
               message: str) -> tuple[Item, str | None]:
    """Stage the move, run `check` on the staged tree, commit; on a failed check or any
    interruption, roll back. Returns (the check's item, the commit sha or None)."""
    src, dest = root / move.src, root / move.dest
    with _signals.deferred():
        _write_journal(root, move)  # outside the try: a journal that is not ours stays
        try:
            _checkpoint("journal")
            if move.made_dir:
                dest.parent.mkdir(parents=True)
            if move.git and move.index:
                _git(root, "mv", "--", move.src, move.dest)
            else:
                os.replace(src, dest)
            _checkpoint("moved")
            _write_atomic(dest, content, move.src_mode)
            if move.git:
                _git(root, "add", "--", move.dest)
            _checkpoint("recorded")
            item = check()
            _checkpoint("checked")
            if not item.ok:
                _rollback(root, move)
                return item, None
            sha = None
            if move.git:
                _checkpoint("commit")
                paths = [move.src, move.dest] if move.index else [move.dest]
                with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
                    f.write(message)
                try:
                    _git(root, "commit", "-q", "-F", f.name, "--", *paths)
                finally:
                    os.unlink(f.name)
                sha = _head(root)
            _journal_path(root).unlink(missing_ok=True)
            return item, sha
        except BaseException:
            with _signals.shielded():
                if move.git and _committed(root, move):
                    _journal_path(root).unlink(missing_ok=True)  # the commit is in: done
                else:
                    _rollback(root, move)
            raise


# ---- the commands ----------------------------------------------------------------------------
def _with_record(path: Path, record: Any) -> bytes:
    """The file's bytes with its PROMOTION literal set to `record` (the file is not touched)."""
    with tempfile.TemporaryDirectory(prefix="z2r-record-") as tmp:
        copy = Path(tmp) / path.name
        copy.write_bytes(path.read_bytes())
        set_literal(copy, "PROMOTION", record)
        return copy.read_bytes()


def _prepare(exercise_id: str, root: Path, op: str) -> tuple[Exercise, Move]:
    missing = [rel for rel in ("chapter/chapter.toml", "site_render/__main__.py",
                               "graders/metadata.py") if not (root / rel).is_file()]
    if missing:
        raise PromoteError(f"{root} is not a checkout of the harness (it lacks "
                           f"{', '.join(missing)}): promotion checks the page too")
    try:
        exercise = get_exercise(exercise_id, root)
    except (ExerciseNotFound, MetadataError) as err:
        raise PromoteError(str(err)) from None
    want, to = ("suggested", "promoted") if op == "promote" else ("promoted", "suggested")
    if exercise.status != want:
        hint = (f"to return it: python -m graders promote --undo {exercise.id}" if op == "promote"
                else f"to promote it: python -m graders promote {exercise.id}")
        raise PromoteError(f"{exercise.id} is {exercise.status} ({exercise.relpath(root)}), not "
                           f"{want}; {hint}")
    src = exercise.relpath(root)
    dest = f"exercises/{to}/{exercise.path.name}"
    if (root / dest).exists():
        raise PromoteError(f"{dest} already exists: remove or rename it first")
    git = in_git_checkout(root)
    index = None
    if git:
        index = _index_entry(root, src)
        if _index_entry(root, dest) is not None:
            raise PromoteError(f"{dest} is in the git index: unstage it first")
    move = Move(op, exercise.id, src, dest, base64.b64encode(exercise.path.read_bytes()).decode(),
                exercise.path.stat().st_mode & 0o7777, index, _head(root) if git else None,
                not (root / dest).parent.is_dir(), git)
    return exercise, move


def _recover_or_refuse(root: Path, dry_run: bool, say: Say) -> None:
    if not _journal_path(root).exists():
        return
    if dry_run:
        raise PromoteError(f"{JOURNAL} is there: an earlier promotion was cut short. Run the "
                           "command without --dry-run; it puts the tree back first")
    recover(root, say)


def promote(exercise_id: str, root: Path = ROOT, *, dry_run: bool = False,
            seeds: int | None = None, say: Say = print) -> int:
    """The gate, then the move. 0 promoted (or, dry run, would be), 1 refused.
    PromoteError for bad usage; KeyboardInterrupt after the tree was put back."""
    root = Path(root).resolve()
    if seeds is not None:
        _check_seeds(seeds)
    _recover_or_refuse(root, dry_run, say)
    exercise, move = _prepare(exercise_id, root, "promote")
    say(f"Gathering the evidence for {exercise.id} (grading, variants, seeds: this takes a "
        "while) ...")
    evidence = gather_evidence(exercise, root, seeds)
    today = dt.datetime.now(dt.UTC)
    record = {"date": today.strftime("%Y-%m-%d"), "evidence_sha256": evidence.digest(),
              "source_sha256": evidence.source_sha256, "seeds": evidence.seeds,
              "checked": [i.key for i in evidence.items]}
    content = _with_record(exercise.path, record)
    if dry_run or not evidence.ok:
        with tempfile.TemporaryDirectory(prefix="z2r-overlay-") as tmp:
            tree = overlay(root, Path(tmp), move.src, move.dest, content)
            evidence.items.append(page_item(tree, exercise.id, move.dest, "promoted"))
        say(evidence.report())
        if dry_run:
            verdict = "every item holds" if evidence.ok else \
                f"{len(evidence.failed)} item(s) fail"
            say(f"\nDry run: {verdict}; nothing was changed.")
        else:
            say(f"\nNot promoted: {len(evidence.failed)} item(s) fail (see 'what to do'); the "
                "tree is unchanged.")
        return 0 if evidence.ok else 1

    message = _commit_message(move, exercise.title, evidence.report() + "\n6. page builds, "
                              "site_render check and pytest collection: passed on the staged "
                              "tree before this commit")
    item, sha = apply_move(root, move, content,
                           lambda: page_item(root, exercise.id, move.dest, "promoted"), message)
    evidence.items.append(item)
    say(evidence.report())
    if not item.ok:
        say("\nNot promoted: the page check failed on the staged tree; everything was put back.")
        return 1
    where = f"committed {sha[:10]}" if sha else "not a git checkout: files moved"
    say(f"\nPromoted: {move.src} -> {move.dest} ({where}); PROMOTION records the date and the "
        f"evidence digest. Undo with: python -m graders promote --undo {exercise.id}")
    return 0


def undo(exercise_id: str, root: Path = ROOT, *, dry_run: bool = False, say: Say = print) -> int:
    """Return a promoted exercise to suggested/ (PROMOTION back to None), page checked."""
    root = Path(root).resolve()
    _recover_or_refuse(root, dry_run, say)
    exercise, move = _prepare(exercise_id, root, "undo")
    content = _with_record(exercise.path, None)
    previous = read_literal(exercise.path, "PROMOTION")
    if dry_run:
        with tempfile.TemporaryDirectory(prefix="z2r-overlay-") as tmp:
            tree = overlay(root, Path(tmp), move.src, move.dest, content)
            item = page_item(tree, exercise.id, move.dest, "suggested", number=1)
        say("\n".join(item.lines()))
        say(f"\nDry run: {exercise.id} {'can' if item.ok else 'cannot'} return to "
            f"{move.dest}; nothing was changed.")
        return 0 if item.ok else 1
    body = f"Its promotion record was: {previous!r}"
    item, sha = apply_move(root, move, content,
                           lambda: page_item(root, exercise.id, move.dest, "suggested", 1),
                           _commit_message(move, exercise.title, body))
    say("\n".join(item.lines()))
    if not item.ok:
        say(f"\n{exercise.id} stays promoted: the page check failed; everything was put back.")
        return 1
    where = f"committed {sha[:10]}" if sha else "files moved"
    say(f"\nReturned {exercise.id} to suggested: {move.src} -> {move.dest} ({where}).")
    return 0
