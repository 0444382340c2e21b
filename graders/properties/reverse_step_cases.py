"""What ex4's grader asks `reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)` and what
it accepts: real schedule steps, the cases, the oracle, the tolerance, and the function as a
weighted sum of (x_t, x0) (`ReverseStep`, `GRADER`). The checks, the diagnosis and the SUITE
are `graders.properties.reverse_step`.

The oracle is `reference.diffusion.posterior_mean`, evaluated in float64 on the same float32
numbers. Schedule numbers come only from real schedules (`make_schedule(T)`, cosine, T drawn
in 1..1000, any step t): the posterior mean's algebraic forms are equal only where
acp_t = acp_prev * (1 - beta_t), and the published fixtures, which broke that identity,
rejected correct answers.

A float32 schedule satisfies the identity only up to rounding (acp is a float32 cumulative
product), and an implementation may lean on it (alpha_t = acp_t / acp_prev, or the denominator
rebuilt as 1 - acp_prev * alpha_t, computed in float32). A schedule number recomputed that way
lands up to  r + u acp_t  away from the given one (r = acp_t - acp_prev (1 - beta_t), the
schedule's own residual, plus one float32 rounding of the recomputed product). So besides the
float32 rounding allowance of `graders.properties.numerics`, the tolerance adds the
first-order effect of that slack on each place a schedule number enters the formula,
doubled. Where 1 - acp_t is small (the first steps; beta_0 ~ 4e-5 for T = 1000) that
allowance is large, as the cancellation in 1 - acp_t genuinely allows: `tolerance()` gives
5.9e-3 of |x_t| + |x0| at T = 1000, t = 0 and 2.3e-3 at t = 1. Elsewhere it is a few 1e-6
(2.2e-6 at T = 100, t = 50; 6.0e-5 at T = 1000's last reverse step, beta = 0.999, where
1 / sqrt(alpha_t) amplifies the rounding), so a wrong coefficient is still caught on the steps
in between (figures: this module's `tolerance` on x_t = x0 = [1]).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import num
from graders.properties.numerics import (
    DTYPES,
    REL_TOL,
    TINY,
    U32,
    dtype_name,
    rows_shape,
    shapes,
    tensor,
    tensor_from,
)
from graders.properties.pair import PairCase, PairGrader
from reference.diffusion import make_schedule
from reference.diffusion import posterior_mean as reference_posterior_mean

NAME = "reverse_posterior_mean"
MAX_STEPS = 1000


SHOWN_ROWS = 3   # rows of a batch's schedule a message spells out


@functools.cache
def schedule(steps: int) -> tuple[list[float], list[float], list[float]]:
    """(beta, acp, acp_prev) of the reference cosine schedule, as Python floats (each one a
    float32 number, exactly)."""
    sched = make_schedule(steps)
    return sched.beta.tolist(), sched.acp.tolist(), sched.acp_prev.tolist()


@dataclasses.dataclass
class Step:
    steps: int                  # T (0 for a constructed first step)
    t: int
    beta: float
    acp: float
    acp_prev: float

    def text(self) -> str:
        where = f"T = {self.steps}, t = {self.t}: " if self.steps else ""
        return (f"{where}beta_t = {num(self.beta)}, acp_t = {num(self.acp)}, "
                f"acp_prev = {num(self.acp_prev)}")


@st.composite
def real_steps(draw: Any, steps: int | None = None) -> Step:
    """A step of a real schedule: any step of any length, or (a third of the draws) one of the
    first or last few steps of a long one, where 1 - acp_t is smallest and largest."""
    steps = steps or draw(st.integers(1, MAX_STEPS))
    if steps > 8 and draw(st.integers(0, 2)) == 0:
        t = draw(st.sampled_from([0, 1, 2, 3, steps - 3, steps - 2, steps - 1]))
    else:
        t = draw(st.integers(0, steps - 1))
    beta, acp, prev = schedule(steps)
    return Step(steps, t, beta[t], acp[t], prev[t])


@dataclasses.dataclass
class StepCase(PairCase):
    names = ("x_t", "x0")
    x_t: torch.Tensor
    x0: torch.Tensor
    beta: Any
    acp: Any
    acp_prev: Any
    form: str                   # "float", "tensor" (0-d) or "rows" (one step per row)
    steps: list[Step]

    @property
    def args(self) -> tuple:
        return (self.x_t, self.x0, self.beta, self.acp, self.acp_prev)

    def where(self) -> str:
        if self.form == "rows":
            shown = SHOWN_ROWS if len(self.steps) > SHOWN_ROWS + 1 else len(self.steps)
            rows = "; ".join(f"row {i}: {s.text()}" for i, s in enumerate(self.steps[:shown]))
            if shown < len(self.steps):
                rows += f"; … {len(self.steps) - shown} more rows"
            return (f"schedule values as tensors of shape {tuple(self.beta.shape)}, one step per"
                    f" row ({rows})")
        how = "Python floats" if self.form == "float" else \
            f"0-d {dtype_name(self.x_t.dtype)} tensors"
        return f"{self.steps[0].text()} (as {how})"

    def with_pair(self, x_t: torch.Tensor, x0: torch.Tensor) -> StepCase:
        return dataclasses.replace(self, x_t=x_t, x0=x0)

    def alone(self, row: int) -> StepCase:
        step = self.steps[row] if self.form == "rows" else self.steps[0]
        return StepCase(self.x_t[row:row + 1], self.x0[row:row + 1], step.beta, step.acp,
                    step.acp_prev, "float", [step])

    def schedule64(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return tuple(torch.as_tensor(v, dtype=torch.float64) if not isinstance(v, torch.Tensor)
                     else v.detach().to(torch.float64)
                     for v in (self.beta, self.acp, self.acp_prev))


def schedule_values(step: Step, form: str, dtype: torch.dtype) -> tuple:
    numbers = (step.beta, step.acp, step.acp_prev)
    if form == "float":
        return numbers
    return tuple(torch.tensor(v, dtype=dtype) for v in numbers)


@st.composite
def cases(draw: Any, step_strategy: st.SearchStrategy | None = None,
          forms: tuple = ("float", "tensor")) -> StepCase:
    dtype = draw(st.sampled_from(DTYPES))
    form = draw(st.sampled_from(forms))
    step = draw(step_strategy if step_strategy is not None else real_steps())
    shape = draw(shapes())
    x_t = tensor_from(draw, shape, dtype)
    x0 = tensor_from(draw, shape, dtype)
    return StepCase(x_t, x0, *schedule_values(step, form, dtype), form, [step])


@st.composite
def batch_cases(draw: Any) -> StepCase:
    """A batch of rows, each at its own step t of one schedule, with the schedule numbers as
    tensors of shape (rows, 1[, 1]): how the training loss and a batched sampler call it."""
    dtype = draw(st.sampled_from(DTYPES))
    steps = draw(st.integers(1, MAX_STEPS))
    rows = draw(st.integers(2, 4))
    shape = (rows,) + tuple(draw(st.lists(st.integers(1, 3), min_size=1, max_size=2)))
    chosen = [draw(real_steps(steps)) for _ in range(rows)]
    x_t = tensor_from(draw, shape, dtype)
    x0 = tensor_from(draw, shape, dtype)
    columns = [torch.tensor([getattr(s, k) for s in chosen], dtype=dtype).reshape(
        rows_shape(shape)) for k in ("beta", "acp", "acp_prev")]
    return StepCase(x_t, x0, *columns, "rows", chosen)


def reference(case: StepCase) -> torch.Tensor:
    return reference_posterior_mean(case.x_t.double(), case.x0.double(), *case.schedule64())


def tolerance(case: StepCase, schedule_slack: bool = True) -> torch.Tensor:
    """Float32 rounding (graders.properties.numerics), amplified by 1 / sqrt(alpha_t), plus
    twice the first-order effect of the schedule's residual r on each occurrence of a schedule
    number (module docstring).

    Why 1 / sqrt(alpha_t): the textbook's noise-prediction form (Ho et al. 2020, Algorithm 2)
    computes eps = (x_t - sqrt(acp_t) x0) / sqrt(1 - acp_t), then
    mu = (x_t - beta_t / sqrt(1 - acp_t) * eps) / sqrt(alpha_t). The numerator's subtraction
    carries a few u (|x_t| + |x0|) of absolute rounding: eps's error, ~u (|x_t| + |x0|) /
    sqrt(1 - acp_t), is multiplied back by beta_t / sqrt(1 - acp_t), and beta_t <= 1 - acp_t,
    so the 1 / sqrt(1 - acp_t) cancels. What is left is divided by sqrt(alpha_t), which the
    0.999 cap on beta lets reach 1 / sqrt(0.001) ~ 32 at a schedule's last step. Where
    alpha_t ~ 1 (almost every step) the allowance is unchanged, so a wrong weight is still
    caught there. At t = 0 (acp_prev = 1) the same bound is how close that form comes to x0:
    about 30 ulps of max(|x_t|, |x0|), not of |x0|, since x_t - (x_t - sqrt(acp_t) x0)
    cancels.

    `schedule_slack=False` drops the residual's allowance: for a constructed last step, where
    acp_t = 1 - beta_t and acp_prev = 1 hold exactly, so the identity costs nothing there."""
    beta, acp, prev = case.schedule64()
    # How far a schedule number recomputed from the other two can land from the given one:
    # the schedule's own residual, plus one float32 rounding of the recomputed product.
    slack = (acp - prev * (1 - beta)).abs() + U32 * acp
    alpha = 1 - beta
    d_beta, d_prev, d_acp = slack / prev, slack / alpha, slack
    w_x0 = beta * prev.sqrt() / (1 - acp)
    w_xt = (1 - prev) * alpha.sqrt() / (1 - acp)
    dw_x0 = w_x0 * (d_beta / beta + d_prev / (2 * prev) + d_acp / (1 - acp))
    dw_xt = alpha.sqrt() / (1 - acp) * d_prev + w_xt * (d_beta / (2 * alpha) + d_acp / (1 - acp))
    x0, x_t = case.x0.double().abs(), case.x_t.double().abs()
    rounding = REL_TOL * (x0 + x_t) / alpha.sqrt() + TINY
    return rounding + 2 * (dw_x0 * x0 + dw_xt * x_t) if schedule_slack else rounding


def weights(learner: RemoteFunction, step: Step,
            dtype: torch.dtype = torch.float64) -> tuple[float, float] | None:
    """(weight of x0, weight of x_t) in the learner's mean at this step: its output for
    x0 = 1, x_t = 0 and for x0 = 0, x_t = 1 (meaningful when it is linear)."""
    return GRADER.responses(learner, step, dtype)


def expected_weights(step: Step) -> tuple[float, float]:
    return GRADER.expected(step)


def weights_line(learner: RemoteFunction, step: Step, expected: bool = False) -> str:
    """The learner's two weights at this step; with `expected`, the right ones beside them and
    the step spelled out (the ladder's worked check, a diagnosis)."""
    got = weights(learner, step)
    if got is None:
        return ""
    if not expected:
        return f"At this step your mean weights x0 by {num(got[0])} and x_t by {num(got[1])}."
    want = expected_weights(step)
    return (f"At {step.text()}, your mean weights x0 by {num(got[0])} (expected "
            f"{num(want[0])}) and x_t by {num(got[1])} (expected {num(want[1])}).")


def step_of(steps: int, t: int) -> Step:
    """Step t of the reference schedule of T = `steps` steps."""
    beta, acp, prev = schedule(steps)
    return Step(steps, t, beta[t], acp[t], prev[t])


def batch_examples() -> list[StepCase]:
    """A batch of three rows, one step of T = 100 per row: the broadcasts check's explicit case,
    and the batch the diagnosis asks row by row (`ReverseStep.small_batch`)."""
    chosen = [step_of(100, t) for t in (0, 50, 99)]
    columns = [tensor([getattr(s, k) for s in chosen]).reshape(3, 1)
               for k in ("beta", "acp", "acp_prev")]
    return [StepCase(tensor([[1.0], [1.0], [1.0]]), tensor([[0.5], [0.5], [0.5]]), *columns, "rows",
                 chosen)]


class ReverseStep(PairGrader):
    """reverse_posterior_mean as a weighted sum of (x_t, x0): what graders.properties.pair
    needs."""
    function = NAME
    params = ("x_t", "x0", "beta_t", "acp_t", "acp_prev")
    short, others, spoken = ("x_t", "x0"), ("y_t", "y0"), ("x_t", "x0")
    schedule = "the schedule values"
    weights = "weights"
    weighted_sum = ("The mean is a weighted sum of x_t and x0: no constant, no clipping, no "
                    "other function of the values.")
    keep_inputs = ("The sampler still needs its inputs after this step: compute a new tensor "
                   "instead of modifying one (x_t * c, not x_t.mul_(c) or x_t *= c).")
    overwritten = "the sampler's x_t and x0"
    no_randomness = ("the posterior mean has no randomness in it; the sampler adds sigma_t * z "
                     "after computing the mean.")
    no_clipping = ("the mean is not clipped; the reverse loop clips its estimate x0_hat before "
                   "this step, not the mean.")
    batch_note = ("it works for one step at a time but not for a batch of steps: the schedule "
                  "values may be tensors of shape (batch, 1), one step per row; use tensor "
                  "operations (** 0.5 or torch.sqrt), not math.sqrt, float() or .item().")
    sweep_word = "steps"
    mid = step_of(100, 50)
    points = (mid, step_of(10, 5), step_of(1000, 500))
    unit_pair = ([0.0, 1.0], [1.0, 0.0])

    def case(self, a: torch.Tensor, b: torch.Tensor, where: Step, form: str) -> StepCase:
        return StepCase(a, b, *schedule_values(where, form, a.dtype), form, [where])

    def reference(self, case: StepCase) -> torch.Tensor:
        return reference(case)

    def tolerance(self, case: StepCase) -> torch.Tensor:
        return tolerance(case)

    def where_text(self, where: Step) -> str:
        return f"T = {where.steps}, t = {where.t}" if where.steps else where.text()

    def small_batch(self) -> StepCase:
        return batch_examples()[0]

    def big_point(self) -> Step:
        return self.mid

    def sweep(self) -> list[Step]:
        """The first, middle and last steps of a short, a medium and a long schedule."""
        return [step_of(steps, t) for steps in (10, 100, 1000)
                for t in sorted({0, 1, 2, 3, steps // 2, steps - 2, steps - 1})]

    def points_text(self, points: list[Step]) -> str:
        by_length: dict[int, list[str]] = {}
        for step in points:
            by_length.setdefault(step.steps, []).append(str(step.t))
        return "; ".join(f"t = {', '.join(ts)} of T = {n}" for n, ts in by_length.items())

    def line_at(self, learner: RemoteFunction, where: Step) -> str:
        return weights_line(learner, where, expected=True)


GRADER = ReverseStep()
