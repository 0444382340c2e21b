"""The promotion gate's evidence: items declared as data, run in order, reported.

An item is a `Check` (number, key, title, and the function that examines the exercise); the
function records what it saw with `item.saw(...)` and each problem with `item.problem(fix, ...)`.
An item holds when it found no problem. Items 1-5 run on the suggested file as it is (their
deterministic facts, never timings, make the evidence digest); item 6, the page, runs later on
the promoted tree (graders/authoring/page_check.py).

1. the shipped stub fails and the reference solution passes;
2. the kill matrix: every stored variant is graded as it declares (bughunt, completion), or no
   measurement can make two choices hold at once (predict-then-run);
3. the verdicts are stable across seeds: Hypothesis seeds for the property graders, reference
   seeds for predict-then-run (where exactly one choice, the intended one, must hold at each);
4. prompt, hint (and choices, or the graded function) are present;
5. the learner's check stays within its time budget.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import resource
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graders.metadata import DRAFTS, ROOT, Exercise, draft_record_path
from graders.metadata.files import read_regular

DEFAULT_SEEDS = {"bughunt": 3, "completion": 3, "predict": 5}
MIN_SEEDS = 2
# CPU seconds of one `python -m graders check EX`, its evaluator child included. Most of it is
# two imports of torch (the check's and the child's), 2-3.5 s each on this project's shared
# 2-core VM, where a bug hunt's whole check took 6.6-7.4 s; a laptop needs less.
CHECK_BUDGET_S = {"bughunt": 20.0, "completion": 20.0, "predict": 60.0}


@dataclasses.dataclass
class Item:
    """One evidence item: what was seen, and the problems found, each with what to do."""
    number: int
    key: str
    title: str
    details: list[str] = dataclasses.field(default_factory=list)
    fixes: list[str] = dataclasses.field(default_factory=list)
    facts: Any = None          # deterministic data for the digest (never timings)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.fixes

    def saw(self, *lines: str) -> None:
        self.details.extend(lines)

    def problem(self, fix: str, *seen: str) -> None:
        """A reason the item does not hold: `fix` says what to do, `seen` what showed it."""
        self.details.extend(seen)
        self.fixes.append(fix)

    def lines(self) -> list[str]:
        mark = "[ok]  " if self.ok else "[FAIL]"
        out = [f"{mark} {self.number}. {self.title}"]
        out += [f"         {line}" for line in self.details]
        out += [f"         what to do: {fix}" for fix in self.fixes]
        return out


@dataclasses.dataclass(frozen=True)
class Check:
    """An evidence item as data: `run(context, item)` examines and records into the item."""
    number: int
    key: str
    title: str
    run: Callable[[Any, Item], None]


def run_checks(checks: tuple[Check, ...], context: Any) -> list[Item]:
    items = []
    for check in checks:
        item = Item(check.number, check.key, check.title)
        check.run(context, item)
        items.append(item)
    return items


def unusable(checks: tuple[Check, ...], exercise: Exercise, why: str, fix: str) -> list[Item]:
    """The checklist when the exercise cannot be graded at all: items 1-3 fail with `why`, the
    metadata is still read, the time budget is not measured."""
    items = []
    for check in checks:
        item = Item(check.number, check.key, check.title)
        if check.key == "metadata":
            metadata(exercise, item)
        elif check.key == "time_budget":
            item.problem("measure it once items 1-3 hold", "not measured: nothing can be graded")
        else:
            item.problem(fix, why)
        items.append(item)
    return items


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
    from graders.authoring.variants import solutions_folder
    variants = solutions_folder(root) / exercise_id
    if variants.is_dir():
        found["variants"] = _tree_sha256(variants, ("*.py", "*.py.txt"))
    found["reference"] = _tree_sha256(root / "reference", ("diffusion.py",))
    record = draft_record_path(root, exercise_id)
    if record.is_file():  # a generator's draft: what qualified it is part of what was checked
        found["draft_record"] = sha256_bytes(read_regular(record))
    return found


@contextlib.contextmanager
def hypothesis_run(profile: str, seed: int | None = None) -> Iterator[None]:
    """Grade under a Hypothesis profile; with `seed`, every property draws from that seed
    (graders.profiles.seeded; the thorough profile draws fresh examples whatever the seed)."""
    from graders.profiles import ENV_VAR, seeded
    old_env = os.environ.get(ENV_VAR)
    os.environ[ENV_VAR] = profile
    try:
        with seeded(seed):
            yield
    finally:
        if old_env is None:
            os.environ.pop(ENV_VAR, None)
        else:
            os.environ[ENV_VAR] = old_env


def score(result: Any) -> str:
    return f"{result.score:g}/{result.max_score:g}"


def cpu_seconds() -> float:
    """CPU time of this process and of every child it has waited for (the toy runs, the
    evaluators): unlike wall-clock time, the same on an idle and on a busy machine."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """fn's value and the CPU seconds it took (see cpu_seconds)."""
    start = cpu_seconds()
    value = fn()
    return value, cpu_seconds() - start


def budget_of(exercise: Exercise) -> float:
    return float(exercise.meta.get("check_budget_s", CHECK_BUDGET_S[exercise.kind]))


def metadata(exercise: Exercise, item: Item, extra: list[str] = ()) -> None:
    """Item 4's common part: prompt and hint written (plus the kind's own `extra` problems)."""
    meta, problems = exercise.meta, list(extra)
    for key in ("prompt", "hint"):
        if not str(meta.get(key, "")).strip():
            problems.append(f"EXERCISE[{key!r}] is empty: write it")
    reflection = exercise.reflection
    if reflection is not None and not reflection.get("question", "").strip():
        problems.append("EXERCISE['reflection']['question'] is empty")
    item.saw(f"prompt {len(meta.get('prompt', ''))} characters, hint "
             f"{len(meta.get('hint', ''))} characters")
    if exercise.choices:
        item.saw(f"choices {', '.join(exercise.choices)}")
    if exercise.function:
        item.saw(f"graded function {exercise.function}")
    for problem in problems:
        item.problem(f"edit the EXERCISE literal of {exercise.relpath()}: {problem}", problem)
    problems += _draft_check(exercise, item)
    item.facts = {"problems": problems}


def _draft_check(exercise: Exercise, item: Item) -> list[str]:
    """A generator's draft: its record is where the generator keeps it, beside the draft
    (exercises/drafts/ID.json, which the release leaves out), and not in the exercise file,
    which learners get once it is promoted; the exercises it overlaps are shown. Returns the
    problems it recorded."""
    from graders.metadata.files import read_literals
    problems = []
    if "DRAFT" in read_literals(exercise.path, ("DRAFT",)):
        problem = (f"{exercise.relpath()} holds a DRAFT literal: the generator's record, which "
                   "names the fix or states the measured answer, in the file learners get")
        problems.append(problem)
        item.problem(f"move the literal's value, as JSON with \"exercise\" and \"file\" added, "
                     f"to {'/'.join(DRAFTS)}/{exercise.id}.json (where the generator now writes "
                     "it) and delete it from the exercise file", problem)
    draft = exercise.draft
    record = draft_record_path(exercise.root or ROOT, exercise.id)
    if draft is not None and record.is_file():
        item.saw(f"drafted by {draft['generator']}; its record (what was changed and what "
                 f"qualified it): {'/'.join(DRAFTS)}/{exercise.id}.json, kept for you, out of "
                 "the exercise file and the learner release")
        for overlap in draft.get("overlaps") or []:
            item.saw(f"overlaps {overlap.get('exercise')}: "
                     + (f"it already grades this function as {overlap['function']}"
                        if "function" in overlap else f"it also turns {overlap.get('key')}"))
    return problems


def check_seeds(count: int) -> None:
    from graders.authoring.transaction import PromoteError
    if count < MIN_SEEDS:
        raise PromoteError(f"--seeds must be at least {MIN_SEEDS} (several seeds, or "
                           "stability is not shown)")
