"""Implementations kept as files, to validate the graders and feed the promotion gate.

They live beside the exercises, one folder per exercise (as rustlings keeps its solutions):
`exercises/solutions/<exercise id>/*.py` (`*.py.txt` for one that must not parse) each define the
exercise's function and a literal

    VARIANT = {"expect": "pass" | "fail",
               "kind": "solution" | "correct" | "wrong" | "hostile",
               "summary": "one line: what this implementation does",
               "killed_by": ["property key", ...],   # wrong ones: checks that must fail
               "state": "failing",                   # optional: the expected state
               "message": "text",                    # optional: must appear in the report
               "time_limit_s": 0.3,                  # optional: per-call limit to grade with
               "misconception": "text"}              # wrong ones: what the diagnosis names
                                                     # ("" when it must name none)

A grader is sound for an exercise when the solution and every correct variant pass, every
wrong or hostile variant fails as declared, and the shipped stub is not complete.

    python -m graders.authoring.variants [EX ...]   the kill matrix: variant -> the checks
                                                    that failed it
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from graders.metadata import ROOT, Exercise, get_exercise
from graders.metadata.files import read_literal
from graders.results import ExerciseResult

EXPECTS = ("pass", "fail")
KINDS = ("solution", "correct", "wrong", "hostile")


@dataclasses.dataclass(frozen=True)
class Variant:
    exercise: str
    name: str
    path: Path
    expect: str
    kind: str
    summary: str
    killed_by: tuple[str, ...] = ()
    state: str = ""
    message: str = ""
    time_limit_s: float | None = None
    misconception: str | None = None   # "" : none may be named; text: the one to be named

    @property
    def expected_state(self) -> str:
        return self.state or ("passing" if self.expect == "pass" else "failing")


def solutions_folder(root: Path | None = None) -> Path:
    """Where every exercise's solution and variants are: exercises/solutions/<id>/."""
    return Path(root if root is not None else ROOT) / "exercises" / "solutions"


def find_variants(exercise_id: str, folder: Path | None = None) -> list[Variant]:
    """The variants of one exercise, read without running them (ValueError if malformed);
    `folder` is the solutions folder (default: this repository's)."""
    base = (folder or solutions_folder()) / exercise_id
    found = []
    # A variant that must not parse is stored as NAME.py.txt, so that linters skip it.
    for path in sorted([*base.glob("*.py"), *base.glob("*.py.txt")]):
        spec = read_literal(path, "VARIANT")
        if not isinstance(spec, dict) or spec.get("expect") not in EXPECTS \
                or spec.get("kind") not in KINDS or not spec.get("summary"):
            raise ValueError(f"{path}: VARIANT must be a dict with expect in {EXPECTS}, kind in "
                             f"{KINDS} and a summary")
        name = path.name.removesuffix(".txt").removesuffix(".py")
        found.append(Variant(exercise_id, name, path, spec["expect"], spec["kind"],
                             spec["summary"], tuple(spec.get("killed_by", ())),
                             spec.get("state", ""), spec.get("message", ""),
                             spec.get("time_limit_s"), spec.get("misconception")))
    return found


@dataclasses.dataclass
class VariantOutcome:
    variant: Variant
    result: ExerciseResult
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def failed_checks(self) -> list[str]:
        return list(self.result.extra_data.get("failed_checks", []))


def check_variant(variant: Variant, exercise: Exercise | None = None,
                  root: Path | None = None) -> VariantOutcome:
    """Grade one variant and compare the outcome with what it declares."""
    exercise = exercise or get_exercise(variant.exercise, root)
    return outcome_of(variant, grade_variants([variant], exercise)[0])


def grade_variants(variants: list[Variant], exercise: Exercise) -> list[ExerciseResult]:
    """Grade variants of one exercise through the evaluator, one child for all of them
    (restarted after a variant that stops it). A variant's own per-call limit groups it."""
    from graders.grading import Job, grade_files
    by_limit: dict[float | None, list[Variant]] = {}
    for v in variants:
        by_limit.setdefault(v.time_limit_s, []).append(v)
    graded: dict[str, ExerciseResult] = {}
    for limit, group in by_limit.items():
        jobs = [Job(exercise, v.path, str(v.path)) for v in group]
        for v, result in zip(group, grade_files(jobs, time_limit=limit), strict=True):
            graded[v.name] = result
    return [graded[v.name] for v in variants]


def outcome_of(variant: Variant, result: ExerciseResult) -> VariantOutcome:
    problems = []
    if result.state != variant.expected_state:
        problems.append(f"state {result.state}, expected {variant.expected_state}")
    failed = set(result.extra_data.get("failed_checks", []))
    missing = [k for k in variant.killed_by if k not in failed]
    if missing:
        problems.append(f"expected these checks to fail, they did not: {', '.join(missing)}")
    if variant.message and variant.message not in result.report():
        problems.append(f"the report does not mention {variant.message!r}")
    named = result.extra_data.get("misconceptions") or []
    if variant.misconception == "" and named:
        problems.append(f"diagnosed as {named[0]!r}, though no misconception is to be named")
    elif variant.misconception and not any(variant.misconception in m for m in named):
        problems.append(f"not diagnosed as {variant.misconception!r} (named: {named or 'none'})")
    return VariantOutcome(variant, result, problems)


def kill_matrix(exercise_id: str, root: Path | None = None) -> list[VariantOutcome]:
    exercise = get_exercise(exercise_id, root)
    variants = find_variants(exercise_id, solutions_folder(root))
    return [outcome_of(v, r) for v, r in zip(variants, grade_variants(variants, exercise),
                                           strict=True)]


def main(argv: list[str] | None = None) -> int:
    import argparse
    parser = argparse.ArgumentParser(prog="python -m graders.authoring.variants",
                                     description="The kill matrix: every stored variant of each "
                                     "exercise graded, and the checks that failed.")
    parser.add_argument("exercises", nargs="*", metavar="EX",
                        help="exercise ids (default: every folder in exercises/solutions/)")
    ids = parser.parse_args(argv).exercises or \
        sorted(p.name for p in solutions_folder().iterdir()
               if p.is_dir() and not p.name.startswith("_"))
    known = {p.name for p in solutions_folder().iterdir() if p.is_dir()}
    unknown = [ex for ex in ids if ex not in known]
    if unknown:
        print(f"error: no stored variants for {', '.join(unknown)} (known: "
              f"{', '.join(sorted(known))})", file=sys.stderr)
        return 2
    bad = 0
    for exercise_id in ids:
        print(f"== {exercise_id}")
        for outcome in kill_matrix(exercise_id):
            v = outcome.variant
            killed = ", ".join(outcome.failed_checks) or "-"
            flag = "ok " if outcome.ok else "BAD"
            print(f"{flag} {v.kind:<8} {v.name:<34} {outcome.result.state:<13} killed by: {killed}")
            for problem in outcome.problems:
                print(f"      {problem}")
            bad += not outcome.ok
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
