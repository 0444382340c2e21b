"""What the two property graders share of their functions (`forward_noise.py`, ex3;
`reverse_step.py`, ex4): each is a weighted sum of a pair of tensors.

Both graded functions are a weighted sum  w_a * a + w_b * b  of their first two arguments,
tensors, with weights computed from schedule numbers (acp; beta_t, acp_t, acp_prev) that come
as Python floats, 0-d tensors or one value per row. So what does not depend on the weights is
the same for both: linearity in the pair, inputs left unchanged, the unit-response probe (for
unit inputs the output holds the two weights). A grader subclasses `PairGrader` (its
function's names, its cases, its reference and tolerance, the few sentences that explain its
function) and its cases provide what `PairCase` lists. What the diagnosis sees of such a
function, and the table that names its misconceptions, is `graders.properties.common`.
"""

from __future__ import annotations

import abc
from typing import Any

import torch

from graders.evaluator.errors import LearnerProblem
from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import PropertyFailure, check_output, num, values
from graders.properties.numerics import (
    changed_argument,
    clone_args,
    dtype_name,
    tensor,
    unit_responses,
    worst_excess,
)


class PairCase(abc.ABC):
    """One call of a graded function: its pair of tensors first, then its schedule numbers.
    A grader's case class names the pair (`names`) and says how its schedule is given."""
    names: tuple[str, str]

    @property
    @abc.abstractmethod
    def args(self) -> tuple:
        """Every argument, in the function's order."""

    @abc.abstractmethod
    def where(self) -> str:
        """The schedule numbers as given (a float, a 0-d tensor, one per row)."""

    @abc.abstractmethod
    def with_pair(self, a: torch.Tensor, b: torch.Tensor) -> PairCase:
        """The same schedule numbers with another pair."""

    @abc.abstractmethod
    def alone(self, row: int) -> PairCase:
        """Row `row` by itself, its schedule numbers as Python floats."""

    def describe(self) -> str:
        """Every argument, for a counterexample."""
        (a, b), (p, q) = self.args[:2], self.names
        return (f"{p} = {values(a)}, {q} = {values(b)}, {self.where()}; "
                f"{dtype_name(a.dtype)}, shape {tuple(a.shape)}")

    def inputs(self) -> str:
        """Dtype and shape, for the contract's message."""
        a = self.args[0]
        return f"{dtype_name(a.dtype)} inputs of shape {tuple(a.shape)}"


def call(learner: RemoteFunction, case: PairCase) -> Any:
    """The learner's output on copies of the case's tensors: a function that modifies its
    inputs is caught by leaves_inputs_unchanged alone, and every other check still compares
    against the inputs as they were."""
    return learner(*clone_args(case.args), describe=case.describe)


class PairGrader(abc.ABC):
    """A grader of a weighted sum of two tensors. Subclasses set the names and texts below and
    build their cases; the checks and probes here are the same for both graders."""
    function: str
    params: tuple[str, ...]          # every argument, the pair first
    short: tuple[str, str]           # the pair in a formula: ("x0", "n")
    others: tuple[str, str]          # a second pair in a formula: ("y0", "m")
    spoken: tuple[str, str]          # the pair in a sentence: ("x0", "the noise")
    schedule: str                    # what the schedule numbers are called: "acp"
    weights: str                     # what the two weights are called: "coefficients"
    weighted_sum: str                # why the function is linear
    keep_inputs: str                 # why the inputs must stay as they were
    overwritten: str                 # whose tensors an in-place change overwrites
    no_randomness: str               # why the same inputs give the same output
    no_clipping: str                 # why large values come back in proportion
    batch_note: str                  # right one step at a time, wrong for a batch
    sweep_word: str                  # what the sweep's points are: "steps"
    mid: Any                         # where the diagnosis probes first
    points: tuple                    # where a float and a tensor schedule are compared
    unit_pair: tuple[list[float], list[float]]   # the pair for the unit probe

    # ---- what a subclass builds
    @abc.abstractmethod
    def case(self, a: torch.Tensor, b: torch.Tensor, where: Any, form: str) -> PairCase:
        """A case of the pair (a, b) at schedule point `where`, its numbers given in `form`
        ("float" or "tensor"); the tensors themselves, not copies."""

    @abc.abstractmethod
    def reference(self, case: Any) -> torch.Tensor:
        """The right output, in float64."""

    @abc.abstractmethod
    def tolerance(self, case: Any) -> torch.Tensor:
        """The allowance for float32 rounding, elementwise."""

    @abc.abstractmethod
    def where_text(self, where: Any) -> str:
        """A schedule point in a message: "acp = 0.5", "T = 100, t = 50"."""

    @abc.abstractmethod
    def small_batch(self) -> PairCase:
        """A batch of a few rows (at most 10 elements), one schedule point per row."""

    @abc.abstractmethod
    def big_point(self) -> Any:
        """Where the diagnosis asks its big batch (graders.properties.common.BIG_ROWS
        points)."""

    @abc.abstractmethod
    def sweep(self) -> list[Any]:
        """Where the unit probe is asked to find a range the function is wrong in."""

    @abc.abstractmethod
    def points_text(self, points: list[Any]) -> str:
        """Points of the sweep in a message."""

    @abc.abstractmethod
    def line_at(self, learner: RemoteFunction, where: Any) -> str:
        """The learner's two weights at `where` beside the right ones ("" without them)."""

    # ---- the shared properties
    def linear(self, learner: RemoteFunction, drawn: tuple[Any, Any, float]) -> None:
        first, second, scale = drawn
        a, b = first.args[:2]
        c, d = second.args[:2]
        outs = []
        for case in (first, second, first.with_pair(a + c, b + d),
                     first.with_pair(scale * a, scale * b)):
            out = call(learner, case)
            check_output(out, a.shape, a.dtype, self.function, case.inputs())
            outs.append(out.detach().double())
        f1, f2, f12, fs = outs
        (p, q), (p2, q2) = self.short, self.others
        kind = dtype_name(a.dtype)
        tol = 3 * (self.tolerance(first) + self.tolerance(second))
        if (i := worst_excess((f12 - (f1 + f2)).abs(), tol)) is not None:
            raise PropertyFailure(
                f"{self.function} is not linear in ({', '.join(self.params[:2])}) at "
                f"{first.where()}: at element {i}, f({p} + {p2}, {q} + {q2}) = {num(f12[i])} "
                f"but f({p}, {q}) + f({p2}, {q2}) = {num(f1[i])} + {num(f2[i])} = "
                f"{num(f1[i] + f2[i])}\n({p} = {num(a[i])}, {p2} = {num(c[i])}, {q} = "
                f"{num(b[i])}, {q2} = {num(d[i])}; {kind}). {self.weighted_sum}")
        tol = 3 * abs(scale) * self.tolerance(first)
        if (i := worst_excess((fs - scale * f1).abs(), tol)) is not None:
            s = num(scale)
            raise PropertyFailure(
                f"{self.function} does not scale with its inputs at {first.where()}: at element "
                f"{i}, f({s}·{p}, {s}·{q}) = {num(fs[i])} but {s}·f({p}, {q}) = "
                f"{num(scale * f1[i])}\n({p} = {num(a[i])}, {q} = {num(b[i])}; {kind}).")

    def leaves_inputs_unchanged(self, learner: RemoteFunction, case: Any) -> None:
        changed = changed_argument(learner, case.args, self.params, case.describe)
        if changed is not None:
            name, old, new = changed
            raise PropertyFailure(
                f"{self.function} changed its argument {name} in place: before the call "
                f"{values(old)}, after it {values(new)} (for {case.describe()}).\n"
                f"{self.keep_inputs}")

    # ---- probes
    def unit(self, where: Any, form: str = "float",
             dtype: torch.dtype = torch.float64) -> PairCase:
        a, b = self.unit_pair
        return self.case(tensor(a, dtype), tensor(b, dtype), where, form)

    def responses(self, learner: RemoteFunction, where: Any,
                  dtype: torch.dtype = torch.float64) -> tuple[float, float] | None:
        """The two numbers the function returns for the unit pair at `where` (its weights,
        when it is linear); None when it raises or returns anything else."""
        case = self.unit(where, dtype=dtype)
        return unit_responses(lambda: call(learner, case))

    def expected(self, where: Any) -> tuple[float, float]:
        """The right two numbers for the unit pair at `where` (the reference's weights)."""
        first, second = self.reference(self.unit(where)).tolist()
        return first, second

    def answer(self, learner: RemoteFunction, case: PairCase) -> torch.Tensor | None:
        """The learner's output as a float64 tensor of the right shape and dtype, else None."""
        try:
            out = call(learner, case)
        except LearnerProblem:
            return None
        first = case.args[0]
        if not isinstance(out, torch.Tensor) or out.shape != first.shape \
                or out.dtype != first.dtype:
            return None
        return out.detach().double()

    def wrong_rows(self, learner: RemoteFunction, case: PairCase) -> list[int] | None:
        """The rows of `case` the learner answers wrong (None: no usable answer at all)."""
        out = self.answer(learner, case)
        if out is None:
            return None
        bad = ~((out - self.reference(case)).abs() <= self.tolerance(case))   # NaN is bad
        return [int(i) for i in bad.reshape(bad.shape[0], -1).any(dim=1).nonzero().reshape(-1)]

    def right(self, learner: RemoteFunction, case: PairCase) -> bool:
        return self.wrong_rows(learner, case) == []
