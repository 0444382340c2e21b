"""ex4's grader: the behaviour of `reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)`.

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
import math
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator import RemoteFunction
from graders.properties.common import (
    NO_ANSWER,
    SHARED_FIRST,
    SHARED_LAST,
    Observed,
    PairCase,
    PairGrader,
    at_point,
    call,
    only_in,
)
from graders.properties.numerics import (
    DTYPES,
    REL_TOL,
    TINY,
    U32,
    clone_args,
    dtype_name,
    nearly,
    rows_shape,
    shapes,
    tensor,
    tensor_from,
    worst_excess,
)
from graders.properties.suite import (
    Property,
    PropertyFailure,
    Suite,
    check_output,
    num,
    values,
)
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


def _schedule_values(step: Step, form: str, dtype: torch.dtype) -> tuple:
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
    return StepCase(x_t, x0, *_schedule_values(step, form, dtype), form, [step])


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


# ---- the properties --------------------------------------------------------------------------
def _fixed_cases() -> list[StepCase]:
    beta, acp, prev = schedule(100)
    step = Step(100, 50, beta[50], acp[50], prev[50])
    rows = [Step(100, t, beta[t], acp[t], prev[t]) for t in (0, 10, 60, 99)]
    columns = [torch.tensor([getattr(s, k) for s in rows]).reshape(4, 1)
               for k in ("beta", "acp", "acp_prev")]
    return [
        StepCase(torch.linspace(-1, 1, 10).reshape(5, 2), torch.linspace(2, -2, 10).reshape(5, 2),
             step.beta, step.acp, step.acp_prev, "float", [step]),
        StepCase(torch.tensor([0.5, -1.5, 2.0], dtype=torch.float64),
             torch.tensor([1.0, 0.25, -0.5], dtype=torch.float64),
             *_schedule_values(step, "tensor", torch.float64), "tensor", [step]),
        StepCase(torch.arange(8.0).reshape(4, 2), -torch.arange(8.0).reshape(4, 2), *columns,
             "rows", rows),
    ]


def returns_tensor(learner: RemoteFunction) -> None:
    for case in _fixed_cases():
        out = call(learner, case)
        check_output(out, case.x_t.shape, case.x_t.dtype, NAME,
                     f"{case.inputs()} and {case.where()}")


def _compare(learner: RemoteFunction, case: StepCase, out: Any, intro: str) -> None:
    ref = reference(case)
    check_output(out, ref.shape, case.x_t.dtype, NAME, case.inputs())
    tol = tolerance(case)
    err = (out.detach().double() - ref).abs()
    i = worst_excess(err, tol)
    if i is None:
        return
    row = case.steps[i[0]] if case.form == "rows" else case.steps[0]
    line = weights_line(learner, row)
    raise PropertyFailure(
        f"{intro}{case.describe()}.\n{NAME} gives {num(out[i])} at x_t = {num(case.x_t[i])}, "
        f"x0 = {num(case.x0[i])}, {row.text()}: that is not the posterior mean (off by "
        f"{err[i].item():.3g}; float32 rounding and the schedule allow {tol[i].item():.2g})."
        + (f"\n{line}" if line else ""))


def agrees_with_reference(learner: RemoteFunction, case: StepCase) -> None:
    _compare(learner, case, call(learner, case), "Smallest failing case found: ")


@st.composite
def first_steps(draw: Any) -> Step:
    """The last reverse step (t = 0) of a real schedule, with beta_t rounded to a multiple of
    2**-24 so that acp_t = 1 - beta_t holds exactly in float32 (acp_prev = 1)."""
    steps = draw(st.integers(1, MAX_STEPS))
    beta0 = schedule(steps)[0][0]
    beta = max(round(beta0 * 2 ** 24), 1) / 2 ** 24
    return Step(steps, 0, beta, 1.0 - beta, 1.0)


def last_step_returns_x0(learner: RemoteFunction, case: StepCase) -> None:
    out = call(learner, case)
    check_output(out, case.x0.shape, case.x0.dtype, NAME, case.inputs())
    err = (out.detach().double() - case.x0.double()).abs()
    if bool((err <= tolerance(case, schedule_slack=False)).all()):  # rounding, no more
        return
    raise PropertyFailure(
        f"At the last reverse step (t = 0, where acp_prev = 1 and acp_t = 1 - beta_t) the "
        f"posterior mean is x0 itself, whatever x_t is.\nFor {case.describe()} your function "
        f"returned {values(out)}, expected {values(case.x0)}.")


@st.composite
def linear_cases(draw: Any) -> tuple[StepCase, StepCase, float]:
    first = draw(cases())
    shape, dtype = tuple(first.x_t.shape), first.x_t.dtype
    second = dataclasses.replace(first, x_t=tensor_from(draw, shape, dtype),
                                 x0=tensor_from(draw, shape, dtype))
    return first, second, draw(st.sampled_from([2.0, -1.0, 0.5, -3.0]))


def broadcasts(learner: RemoteFunction, case: StepCase) -> None:
    out = call(learner, case)
    check_output(out, case.x_t.shape, case.x_t.dtype, NAME,
                 f"{case.inputs()} with {case.where()}")
    for i, step in enumerate(case.steps):
        alone = StepCase(case.x_t[i], case.x0[i], step.beta, step.acp, step.acp_prev, "float",
                     [step])
        single = call(learner, alone)
        check_output(single, alone.x_t.shape, alone.x_t.dtype, NAME, alone.inputs())
        tol = 2 * tolerance(alone)
        err = (out[i].detach().double() - single.detach().double()).abs()
        if not bool((err <= tol).all()):
            raise PropertyFailure(
                f"With a batch of {len(case.steps)} rows, each at its own step, and "
                f"{case.where()}:\nrow {i} of the batched output is {values(out[i])}, "
                f"but calling with row {i} alone (schedule values as floats) gives "
                f"{values(single)}. Each row must use its own row of the schedule tensors.")
    _compare(learner, case, out, "In a batch, one step per row: ")


def deterministic(learner: RemoteFunction, case: StepCase) -> None:
    first = learner(*clone_args(case.args), describe=case.describe)
    second = learner(*clone_args(case.args), describe=case.describe)
    check_output(first, case.x_t.shape, case.x_t.dtype, NAME, case.inputs())
    check_output(second, case.x_t.shape, case.x_t.dtype, NAME, case.inputs())
    if not torch.equal(first, second):
        raise PropertyFailure(
            f"Two calls with identical inputs returned different values: {values(first)} then "
            f"{values(second)} (for {case.describe()}).\nThe posterior mean is a fixed "
            "function of its inputs; the sampler adds its noise after the mean, outside this "
            "function.")


def _step(steps: int, t: int) -> Step:
    beta, acp, prev = schedule(steps)
    return Step(steps, t, beta[t], acp[t], prev[t])


def _case(x_t: list, x0: list, step: Step, form: str = "float",
          dtype: torch.dtype = torch.float32) -> StepCase:
    return StepCase(tensor(x_t, dtype), tensor(x0, dtype), *_schedule_values(step, form, dtype),
                    form, [step])


def _agreement_examples() -> list[StepCase]:
    mid = _step(100, 50)
    g = torch.Generator().manual_seed(1)
    early = _step(1000, 1)   # T = 1000's second-to-last reverse step: 1 - acp_t is tiny
    ring = [torch.randn(2000, 2, generator=g) for _ in range(2)]   # the sampler's size
    return [_case([0.0], [1.0], mid), _case([1.0], [0.0], mid),
            _case([0.5], [0.25], _step(10, 5)),                   # the probe's, asked again
            _case([1.0], [0.0], _step(1000, 500), "tensor", torch.float64),
            _case([1.0, -2.0], [0.5, 3.0], early), _case([1.0, -2.0], [0.5, 3.0], _step(1000, 2)),
            _case([1.0, -2.0], [0.5, 3.0], _step(1000, 999), "tensor"),
            StepCase(ring[0], ring[1], *_schedule_values(early, "float", torch.float32), "float",
                 [early]),
            _sampler_batch()]


def _sampler_batch() -> StepCase:
    """A batch the size the chapter samples (256 ring points), each row at its own step of
    T = 100: the drawn cases stay small for speed, and a function must not be right on small
    inputs only."""
    g = torch.Generator().manual_seed(0)
    chosen = [_step(100, int(t)) for t in torch.randint(0, 100, (256,), generator=g)]
    columns = [tensor([getattr(s, k) for s in chosen]).reshape(256, 1)
               for k in ("beta", "acp", "acp_prev")]
    return StepCase(torch.randn(256, 2, generator=g), torch.randn(256, 2, generator=g), *columns,
                "rows", chosen)


def _last_step_examples() -> list[StepCase]:
    step = Step(100, 0, 10591 / 2 ** 24, 1 - 10591 / 2 ** 24, 1.0)  # T = 100's beta_0, rounded
    return [_case([5.0], [1.0], step)]


def _linear_examples() -> list[tuple[StepCase, StepCase, float]]:
    zero = _case([0.0], [0.0], _step(100, 50))
    big = _case([1e4], [-1e4], _step(100, 50))
    return [(zero, zero, 2.0), (big, big, 2.0)]


def _batch_examples() -> list[StepCase]:
    chosen = [_step(100, t) for t in (0, 50, 99)]
    columns = [tensor([getattr(s, k) for s in chosen]).reshape(3, 1)
               for k in ("beta", "acp", "acp_prev")]
    return [StepCase(tensor([[1.0], [1.0], [1.0]]), tensor([[0.5], [0.5], [0.5]]), *columns, "rows",
                 chosen)]


class ReverseStep(PairGrader):
    """reverse_posterior_mean as a weighted sum of (x_t, x0): what graders.properties.common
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
    mid = _step(100, 50)
    points = (mid, _step(10, 5), _step(1000, 500))
    unit_pair = ([0.0, 1.0], [1.0, 0.0])

    def case(self, a: torch.Tensor, b: torch.Tensor, where: Step, form: str) -> StepCase:
        return StepCase(a, b, *_schedule_values(where, form, a.dtype), form, [where])

    def reference(self, case: StepCase) -> torch.Tensor:
        return reference(case)

    def tolerance(self, case: StepCase) -> torch.Tensor:
        return tolerance(case)

    def where_text(self, where: Step) -> str:
        return f"T = {where.steps}, t = {where.t}" if where.steps else where.text()

    def small_batch(self) -> StepCase:
        return _batch_examples()[0]

    def big_point(self) -> Step:
        return self.mid

    def sweep(self) -> list[Step]:
        """The first, middle and last steps of a short, a medium and a long schedule."""
        return [_step(steps, t) for steps in (10, 100, 1000)
                for t in sorted({0, 1, 2, 3, steps // 2, steps - 2, steps - 1})]

    def points_text(self, points: list[Step]) -> str:
        by_length: dict[int, list[str]] = {}
        for step in points:
            by_length.setdefault(step.steps, []).append(str(step.t))
        return "; ".join(f"t = {', '.join(ts)} of T = {n}" for n, ts in by_length.items())

    def line_at(self, learner: RemoteFunction, where: Step) -> str:
        return weights_line(learner, where, expected=True)


GRADER = ReverseStep()


PROPERTIES = [
    Property("returns_tensor", "returns a tensor of the inputs' shape and dtype",
             returns_tensor, None),
    Property("agrees_with_reference", "agrees with the reference posterior_mean on real "
             "cosine schedules (T in 1..1000, any step)", agrees_with_reference, cases(),
             _agreement_examples),
    Property("last_step_returns_x0", "the last step (acp_prev = 1) returns x0, up to float32 "
             "rounding",
             last_step_returns_x0, cases(step_strategy=first_steps()), _last_step_examples,
             share=0.5),
    Property("linear", "linear in (x_t, x0)", GRADER.linear, linear_cases(), _linear_examples,
             share=0.5),
    Property("broadcasts", "broadcasts over a batch with one step per row",
             broadcasts, batch_cases(), _batch_examples, share=0.5),
    Property("deterministic", "the same inputs give the same output", deterministic, cases(),
             lambda: [_case([1.0, -2.0], [0.5, 3.0], _step(100, 50))], share=0.4),
    Property("leaves_inputs_unchanged", "leaves its inputs unchanged",
             GRADER.leaves_inputs_unchanged, st.one_of(cases(), batch_cases()),
             lambda: [_case([1.0, -2.0], [0.5, 3.0], _step(100, 50), "tensor")]
             + _batch_examples(), share=0.4),
]


# ---- not attempted, and the misconceptions --------------------------------------------------
def probe(learner: RemoteFunction) -> Any:
    beta, acp, prev = schedule(10)
    return learner(torch.tensor([0.5]), torch.tensor([0.25]), beta[5], acp[5], prev[5],
                   describe=lambda: "x_t = [0.5], x0 = [0.25], T = 10, t = 5")


@dataclasses.dataclass(frozen=True)
class Seen:
    """The learner's two weights of the mean at one step, the right ones and the schedule."""
    w0: float          # x0's weight
    w1: float          # x_t's weight
    want0: float
    want1: float
    beta: float
    acp: float
    prev: float        # acp_prev

    @property
    def alpha(self) -> float:
        return 1 - self.beta


def _is_ddim(s: Seen) -> bool:
    ddim_xt = math.sqrt((1 - s.prev) / (1 - s.acp))
    return nearly(s.w1, ddim_xt) and nearly(s.w0, math.sqrt(s.prev) - ddim_xt * math.sqrt(s.acp))


def _point(seen: Observed) -> Seen | str | None:
    """The weights at the grader's first step when the agreement check failed and they are
    wrong there (None when they are right; NO_ANSWER when there are no two numbers, or when
    the agreement check passed: then the weights at one step explain nothing)."""
    step = GRADER.mid
    got = weights(seen.learner, step)
    if got is None:
        return NO_ANSWER
    want = expected_weights(step)
    if nearly(got[0], want[0]) and nearly(got[1], want[1]):
        return None
    if "agrees_with_reference" not in seen.failed:
        return NO_ANSWER
    return Seen(*got, *want, step.beta, step.acp, step.acp_prev)


def _nearly_message(s: Seen) -> str:
    return (f"the weights are nearly right but not quite (x0 × {num(s.w0)} against "
            f"{num(s.want0)}, x_t × {num(s.w1)} against {num(s.want1)} at "
            f"{GRADER.mid.text()}): look for a small constant added somewhere (an epsilon in a "
            "denominator?), or a computation at lower precision.")


def _hand_check(s: Seen) -> str:
    consistent = s.w0 + s.w1 * math.sqrt(s.acp)
    return (f"at {GRADER.mid.text()} your mean weights x0 by {num(s.w0)} (expected "
            f"{num(s.want0)}) and x_t by {num(s.w1)} (expected {num(s.want1)}). A check you can "
            f"do by hand: a noise-free x_t = sqrt(acp_t) x0 must step to sqrt(acp_prev) x0, so "
            f"x0's weight plus sqrt(acp_t) times x_t's weight must be sqrt(acp_prev) = "
            f"{num(math.sqrt(s.prev))}; yours give {num(consistent)}.")


# What was seen, first match wins: the shared rows, then the weights at one step.
MISCONCEPTIONS = (
    *SHARED_FIRST,
    at_point(lambda s: nearly(s.w0, s.want1) and nearly(s.w1, s.want0),
             "the weights of x0 and x_t are swapped."),
    at_point(lambda s: nearly(s.w0, 1.0) and nearly(s.w1, 0.0),
             "it returns x0 unchanged, which is right only at the last step "
             "(acp_prev = 1)."),
    at_point(lambda s: nearly(s.w0, 0.0) and nearly(s.w1, 1.0),
             "it returns x_t unchanged: the step makes no progress towards x0."),
    at_point(_is_ddim,
             "this is the deterministic DDIM update (eta = 0), which moves x_t along its "
             "noise estimate; the DDPM posterior mean weights x0 and x_t as in the "
             "prompt's formula."),
    at_point(lambda s: nearly(s.w0, s.beta * s.prev / (1 - s.acp)) and nearly(s.w1, s.want1),
             "the x0 weight uses acp_prev where its square root belongs."),
    at_point(lambda s: nearly(s.w0, s.want0)
             and nearly(s.w1, (1 - s.prev) * s.alpha / (1 - s.acp)),
             "the x_t weight uses alpha_t = 1 - beta_t where its square root belongs."),
    at_point(lambda s: nearly(s.w0, s.want0)
             and nearly(s.w1, (1 - s.prev) * math.sqrt(s.acp) / (1 - s.acp)),
             "the x_t weight uses acp_t (the cumulative product) where alpha_t = "
             "1 - beta_t (this step's share) belongs."),
    at_point(lambda s: nearly(s.w0, s.beta * math.sqrt(s.acp) / (1 - s.acp))
             and nearly(s.w1, s.want1),
             "the x0 weight uses acp_t where acp_prev belongs."),
    at_point(lambda s: nearly(s.w0, s.beta * math.sqrt(s.prev) / (1 - s.prev))
             and nearly(s.w1, math.sqrt(s.alpha)),
             "it divides by 1 - acp_prev; the denominator of both weights is 1 - acp_t."),
    at_point(lambda s: nearly(s.w0, -s.want0) or nearly(s.w1, -s.want1),
             "one of the two weights has the wrong sign."),
    at_point(lambda s: nearly(s.w0, s.want0, 1e-2) and nearly(s.w1, s.want1, 1e-2),
             _nearly_message),
    at_point(lambda s: True, _hand_check),
    *SHARED_LAST,
    only_in(lambda step: step.t == 0, "the last reverse step, t = 0, where acp_prev = 1",
            "There the x_t weight is 0 and the mean is x0 itself: look for a division by "
            "1 - acp_prev, or a special case on t that breaks it."),
    only_in(lambda step: 1 - step.acp < 1e-3,
            "the first steps of a long schedule, where 1 - acp_t is tiny",
            "Use 1 - acp_t as it is, however small: look for a clamp, a max(), an epsilon "
            "added to it, or a special case on t."),
    only_in(lambda step: step.beta > 0.5,
            "the last steps of a schedule, where beta_t is largest",
            "Look for a clamp on beta_t or on alpha_t = 1 - beta_t, or a threshold on t."),
)


def diagnose(learner: RemoteFunction, failed: set[str]) -> list[str]:
    return GRADER.diagnose(learner, failed, MISCONCEPTIONS, _point)


def worked_check(learner: RemoteFunction) -> str:
    """The ladder's last step: one real step, the learner's weights and the right ones."""
    beta, acp, prev = schedule(100)
    step = Step(100, 50, beta[50], acp[50], prev[50])
    line = weights_line(learner, step, expected=True)
    if not line:
        return (f"{NAME} did not return two numbers for x_t = [0, 1], x0 = [1, 0] at "
                f"{step.text()}: make it return a tensor shaped like x_t first.")
    return ("Worked check: with x_t = [0, 1] and x0 = [1, 0] the output holds the two weights "
            "of the mean. " + line)


SUITE = Suite(
    function=NAME,
    params=GRADER.params,
    properties=PROPERTIES,
    probe=probe,
    diagnose=diagnose,
    worked=worked_check,
    not_attempted_text=(
        "Not attempted yet: reverse_posterior_mean raises NotImplementedError. Implement it "
        "from the formula in the prompt, then run pytest -k ex4 again."),
)
