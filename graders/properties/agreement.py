"""The agreement grader: a drafted exercise's function against the reference's, on real inputs.

For a function of the reference with no property grader of its own, the exercise generator
(graders/authoring/draft/) ships this one. It is derived from two things only: the function's
signature and the inputs the region's own code really passes it. Those inputs are recorded
here, in the trusted process, by running the region's callers at a few small sizes with the function
wrapped (`real_calls`); the reference is trusted code, the learner's function is called only
through the evaluator. The properties:

    returns_tensor            the reference's shape and dtype on every real input
    agrees_on_real_inputs     the reference's values on every real input (no randomness)
    agrees_on_similar_inputs  the same on row subsets of them, drawn by Hypothesis
    leaves_inputs_unchanged   no argument modified in place
    deterministic             the same input twice gives the same output

Agreement says *that* a function is wrong, not *why*: it diagnoses no misconception, which is
why the generator ranks such candidates below those a named property kills, and its draft
lists properties a person should add.

Tolerance: as in graders.properties.numerics, float32 rounding through a handful of
operations, K u = 32 * 2**-24 relative to the size of the inputs, here the largest magnitude
among all arguments (plus 1, for functions of small integers such as timesteps):
`REL_TOL * (1 + sum of each argument's largest magnitude)`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import Property, PropertyFailure, Suite, check_output, num, values
from graders.properties.numerics import REL_TOL, clone_args, worst_excess

TRACE_STEPS = (2, 10, 50, 100)   # schedule lengths the callers are run at
MAX_CALLS = 24                   # real calls kept per function (evenly spaced)


class NoRealInputs(LookupError):
    """The region has no driver, or its code never calls the function with plain values."""


@dataclasses.dataclass(frozen=True)
class Call:
    args: tuple                  # tensors and Python numbers, as the region passed them
    where: str                   # "Denoiser(..., steps=10)": which real use this is

    def describe(self) -> str:
        parts = []
        for a in self.args:
            if isinstance(a, torch.Tensor):
                dtype = str(a.dtype).replace("torch.", "")
                parts.append(f"{values(a)} ({dtype}, shape {tuple(a.shape)})")
            elif isinstance(a, (int, float)):
                parts.append(num(a))
            else:
                parts.append(type(a).__name__)
        return f"({', '.join(parts)}) as {self.where}"


def _run_core(steps: int) -> None:
    """What the core region's own callers do, at one small size: a schedule, a denoiser
    (its timestep embedding), one training loss (the forward process) and one sampling loop
    (the reverse steps)."""
    import reference.diffusion as rd
    gen = torch.Generator().manual_seed(steps)
    sched = rd.make_schedule(steps)
    model = rd.Denoiser(2, 16, steps)
    rd.diffusion_loss(model, rd.make_ring(8, gen), sched, gen)
    rd.p_sample_loop(model, sched, torch.randn(steps + 1, 4, 2, generator=gen))


DRIVERS: dict[str, Callable[[int], None]] = {"core": _run_core}


@functools.cache
def real_calls(function: str, region: str = "core") -> tuple[Call, ...]:
    """The calls the region's code makes to `function` (positional arguments, cloned), at
    every size of TRACE_STEPS; at most MAX_CALLS, evenly spaced. Deterministic."""
    import reference.diffusion as rd
    if region not in DRIVERS:
        raise NoRealInputs(f"no driver records the real inputs of region {region!r} (known: "
                           f"{', '.join(DRIVERS)})")
    original = getattr(rd, function, None)
    if not callable(original):
        raise NoRealInputs(f"reference.diffusion has no function {function!r}")
    seen: list[Call] = []
    where = [""]

    def recording(*args: Any, **kwargs: Any) -> Any:
        if not kwargs:
            seen.append(Call(clone_args(args), where[0]))
        return original(*args, **kwargs)

    with torch.random.fork_rng(), torch.inference_mode(False):
        torch.manual_seed(0)
        setattr(rd, function, recording)
        try:
            for steps in TRACE_STEPS:
                where[0] = f"the {region} region uses it with T = {steps} steps"
                DRIVERS[region](steps)
        finally:
            setattr(rd, function, original)
    if len(seen) > MAX_CALLS:
        picks = sorted({round(i * (len(seen) - 1) / (MAX_CALLS - 1)) for i in range(MAX_CALLS)})
        seen = [seen[i] for i in picks]
    return tuple(seen)


def plain(call: Call) -> bool:
    """Arguments the evaluator can carry: dense real tensors and real numbers."""
    return all((isinstance(a, torch.Tensor) and not a.is_complex() and a.layout == torch.strided)
               or (isinstance(a, (int, float)) and not isinstance(a, bool)) for a in call.args)


def gradable(function: str, region: str = "core") -> str:
    """'' when the agreement grader can grade `function`, else why not (one line)."""
    try:
        calls = real_calls(function, region)
    except NoRealInputs as err:
        return str(err)
    if not calls:
        return f"the {region} region never calls {function} with positional arguments"
    if not all(plain(c) for c in calls):
        return (f"{function} takes arguments the evaluator cannot carry (models, generators, "
                "schedules): only tensors and numbers cross the trust boundary")
    import reference.diffusion as rd
    out = getattr(rd, function)(*clone_args(calls[0].args))
    if not isinstance(out, torch.Tensor):
        return (f"{function} returns {type(out).__name__}, not a tensor: only tensors cross "
                "the trust boundary")
    return ""


def tolerance(args: tuple) -> float:
    size = sum(float(a.detach().abs().max()) if isinstance(a, torch.Tensor) and a.numel()
               else abs(float(a)) if not isinstance(a, torch.Tensor) else 0.0 for a in args)
    return REL_TOL * (1.0 + size)


@functools.cache
def agreement_suite(reference: str, graded: str, region: str = "core") -> Suite:
    """The agreement grader of `graded`, whose oracle is reference.diffusion.`reference`."""
    import reference.diffusion as rd
    oracle = getattr(rd, reference)
    calls = real_calls(reference, region)
    problem = gradable(reference, region)
    if problem:
        raise NoRealInputs(problem)
    checks = _Agreement(oracle, calls, graded)
    props = [
        Property("returns_tensor", "returns a tensor of the reference's shape and dtype",
                 checks.returns_tensor, None),
        Property("agrees_on_real_inputs", f"agrees with the reference {reference} on the "
                 f"inputs the {region} region really passes it", checks.agrees_on_real_inputs,
                 None),
        Property("agrees_on_similar_inputs", "agrees on row subsets of those inputs",
                 checks.compare, similar_calls(calls), share=0.5),
        Property("leaves_inputs_unchanged", "leaves its inputs unchanged",
                 checks.leaves_inputs_unchanged, None),
        Property("deterministic", "the same input gives the same output", checks.deterministic,
                 None),
    ]
    params = tuple(_parameters(oracle)[:len(calls[0].args)])

    def probe(learner: RemoteFunction) -> Any:
        return learner(*clone_args(calls[0].args), describe=calls[0].describe)

    return Suite(function=graded, params=params, properties=props, probe=probe,
                 diagnose=lambda learner, failed: [],
                 not_attempted_text=f"Not attempted yet: {graded} raises NotImplementedError.")


class _Agreement:
    """The checks of one agreement grader: the learner's `graded` against the reference's
    `oracle` on the region's real calls."""

    def __init__(self, oracle: Callable, calls: list[Call], graded: str):
        self.oracle, self.calls, self.graded = oracle, calls, graded

    def expected(self, args: tuple) -> torch.Tensor:
        with torch.inference_mode(False):
            return self.oracle(*clone_args(args))

    def compare(self, learner: RemoteFunction, call: Call) -> None:
        graded = self.graded
        out = learner(*clone_args(call.args), describe=call.describe)
        want = self.expected(call.args)
        check_output(out, want.shape, want.dtype, graded, f"the input {call.describe()}")
        err = (out.detach().double() - want.double()).abs()
        tol = torch.full_like(err, tolerance(call.args))
        i = worst_excess(err, tol)
        if i is None:
            return
        raise PropertyFailure(
            f"For {call.describe()}: {graded} gives {num(out[i])} at element {list(i)}, which "
            f"is off from the reference by {err[i].item():.3g} (float32 rounding allows "
            f"{tol[i].item():.2g}).\nThe output of {graded} as a whole: {values(out)}.")

    def returns_tensor(self, learner: RemoteFunction) -> None:
        shapes: set[tuple] = set()
        for call in self.calls:
            key = tuple(tuple(a.shape) if isinstance(a, torch.Tensor) else () for a in call.args)
            if key in shapes:
                continue
            shapes.add(key)
            want = self.expected(call.args)
            out = learner(*clone_args(call.args), describe=call.describe)
            check_output(out, want.shape, want.dtype, self.graded,
                         f"the input {call.describe()}")

    def agrees_on_real_inputs(self, learner: RemoteFunction) -> None:
        for call in self.calls:
            self.compare(learner, call)

    def leaves_inputs_unchanged(self, learner: RemoteFunction) -> None:
        for call in self.calls[:3]:
            args = clone_args(call.args)
            learner(*args, describe=call.describe)
            for k, (old, new) in enumerate(zip(call.args, args, strict=True)):
                if isinstance(old, torch.Tensor) and not torch.equal(old, new):
                    raise PropertyFailure(
                        f"{self.graded} changed its argument {k + 1} in place for "
                        f"{call.describe()}: before {values(old)}, after {values(new)}. The "
                        "caller uses its tensors again afterwards: compute a new tensor.")

    def deterministic(self, learner: RemoteFunction) -> None:
        call = self.calls[len(self.calls) // 2]
        first = learner(*clone_args(call.args), describe=call.describe)
        second = learner(*clone_args(call.args), describe=call.describe)
        if isinstance(first, torch.Tensor) and isinstance(second, torch.Tensor) \
                and first.shape == second.shape and not torch.equal(first, second):
            raise PropertyFailure(f"{self.graded} returned different values for the same "
                                  f"input {call.describe()}: it must depend on its inputs only.")


def _parameters(fn: Callable) -> list[str]:
    import inspect
    return list(inspect.signature(fn).parameters)


def similar_calls(calls: tuple[Call, ...]) -> st.SearchStrategy:
    """A real call with a subset of its rows (the same rows of every tensor whose first
    dimension is the batch), in any order: inputs of the kind the region passes."""
    @st.composite
    def draw(draw_: Any) -> Call:
        call = draw_(st.sampled_from(calls))
        tensors = [a for a in call.args if isinstance(a, torch.Tensor) and a.dim() >= 1]
        if not tensors:
            return call
        rows = tensors[0].shape[0]
        if rows < 2:
            return call
        order = draw_(st.permutations(range(rows)))
        keep = draw_(st.integers(1, rows))
        index = torch.tensor(order[:keep])
        args = tuple(a[index] if isinstance(a, torch.Tensor) and a.dim() >= 1
                     and a.shape[0] == rows else a for a in call.args)
        return Call(args, f"{call.where} (rows {index.tolist()[:8]}"
                          f"{'…' if keep > 8 else ''})")
    return draw()


# ---- properties a person could add -----------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Suggestion:
    key: str
    text: str
    check: Callable[[Callable, Call], bool]   # True when the law holds for fn on the call


def _bounded(limit: float) -> Callable[[Callable, Call], bool]:
    def check(fn: Callable, call: Call) -> bool:
        out = fn(*clone_args(call.args))
        return isinstance(out, torch.Tensor) and bool(torch.isfinite(out).all()) \
            and float(out.detach().abs().max()) <= limit * (1 + 1e-6)
    return check


def _rowwise(fn: Callable, call: Call) -> bool:
    """Each output row depends on its own input row only: the rows of a reversed batch come
    back reversed."""
    tensors = [a for a in call.args if isinstance(a, torch.Tensor) and a.dim() >= 1]
    if not tensors or tensors[0].shape[0] < 2:
        return True
    rows = tensors[0].shape[0]
    index = torch.arange(rows - 1, -1, -1)
    flipped = tuple(a[index] if isinstance(a, torch.Tensor) and a.dim() >= 1
                    and a.shape[0] == rows else a for a in call.args)
    out, out_flipped = fn(*clone_args(call.args)), fn(*clone_args(flipped))
    if not (isinstance(out, torch.Tensor) and isinstance(out_flipped, torch.Tensor)) \
            or out.shape != out_flipped.shape or out.dim() == 0 or out.shape[0] != rows:
        return False
    err = (out[index].double() - out_flipped.double()).abs().max()
    return float(err) <= tolerance(call.args)


def _linear(fn: Callable, call: Call) -> bool:
    """Linear in its floating tensor arguments: f(2 x) = 2 f(x)."""
    def floating(a: Any) -> bool:
        return isinstance(a, torch.Tensor) and a.is_floating_point() and a.dim() >= 1
    if not any(floating(a) for a in call.args):
        return False
    doubled = tuple(2 * a if floating(a) else a for a in call.args)
    out, out2 = fn(*clone_args(call.args)), fn(*clone_args(doubled))
    if not (isinstance(out, torch.Tensor) and isinstance(out2, torch.Tensor)) \
            or out.shape != out2.shape:
        return False
    return float((out2.double() - 2 * out.double()).abs().max()) <= 2 * tolerance(doubled)


def suggestions(reference: str, region: str = "core") -> list[Suggestion]:
    """Candidate laws, kept when they hold for the reference on every real input."""
    import reference.diffusion as rd
    oracle = getattr(rd, reference)
    calls = real_calls(reference, region)
    with torch.inference_mode(False):
        outs = [oracle(*clone_args(c.args)) for c in calls]
    largest = max(float(o.detach().abs().max()) for o in outs)
    limit = float(2 ** math.ceil(math.log2(largest))) if largest > 0 else 1.0
    laws = [Suggestion("bounded", f"every output value lies in [-{limit:g}, {limit:g}]",
                       _bounded(limit)),
            Suggestion("rowwise", "each output row depends only on its own input row (a "
                       "reversed batch comes back reversed)", _rowwise),
            Suggestion("linear", "linear in its tensor inputs: doubling them doubles the "
                       "output", _linear)]
    with torch.inference_mode(False):
        return [law for law in laws if all(law.check(oracle, c) for c in calls)]
