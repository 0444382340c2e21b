"""Stage 1 of `draft bughunt` (measure.py has the others): every mutant run on the region's
real inputs (silent: it runs, with the reference's shapes and dtypes and finite values),
its outputs on the grader's inputs compared with the existing exercises' files (a duplicate)
and with the other mutants (twins are measured once). In one evaluator."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from graders.authoring.draft.measure import Record, Target, each_in_evaluators
from graders.authoring.draft.record import reference_of
from graders.metadata import Exercise


# ---- stage 1: static silence, behaviour, duplicates ------------------------------------------
def _calls(record: Record, evaluator: Any, inputs: list[tuple]) -> list[Any]:
    """The mutant's outputs on `inputs` (None where it raised); raises LearnerStopped."""
    from graders.evaluator.errors import LearnerProblem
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

    each_in_evaluators(records, lambda r: r.path,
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
        from graders.evaluator.errors import LearnerProblem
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
    each_in_evaluators(items, lambda i: i[1].path, run_existing, lambda i, why: None)
    return exercise_outputs


def _judge_mutant(record: Record, evaluator: Any, by_target: dict[str, list[tuple]],
                  exercise_outputs: dict[str, list[tuple[str, list]]]) -> None:
    """Drop `record` unless it runs silently on the region's real inputs and differs from
    every existing exercise on the grader's inputs."""
    from graders.evaluator.errors import LearnerProblem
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
