"""ex4's grader: the behaviour of `reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)`.

The oracle is `reference.diffusion.posterior_mean`, evaluated in float64 on the same float32
numbers, on steps of real schedules only; the cases, the oracle and the tolerance (the schedule
identity's residual, the 1 / sqrt(alpha_t) amplification) are
`graders.properties.reverse_step_cases`. Here: the checks (`PROPERTIES`), what the diagnosis
reads at one step and the misconceptions it names (`MISCONCEPTIONS`, over the rows
graders/properties/common.py shares), the ladder's worked check, and the `SUITE` that
EXERCISE["grader"] names.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import Property, PropertyFailure, Suite, check_output, num, values
from graders.properties.common import (
    NO_ANSWER,
    SHARED_FIRST,
    SHARED_LAST,
    Observed,
    at_point,
    diagnosis,
    only_in,
)
from graders.properties.numerics import clone_args, nearly, tensor, tensor_from, worst_excess
from graders.properties.pair import call
from graders.properties.reverse_step_cases import (
    GRADER,
    MAX_STEPS,
    NAME,
    Step,
    StepCase,
    batch_cases,
    batch_examples,
    cases,
    expected_weights,
    reference,
    schedule,
    schedule_values,
    step_of,
    tolerance,
    weights,
    weights_line,
)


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
             *schedule_values(step, "tensor", torch.float64), "tensor", [step]),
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


def _case(x_t: list, x0: list, step: Step, form: str = "float",
          dtype: torch.dtype = torch.float32) -> StepCase:
    return StepCase(tensor(x_t, dtype), tensor(x0, dtype), *schedule_values(step, form, dtype),
                    form, [step])


def _agreement_examples() -> list[StepCase]:
    mid = step_of(100, 50)
    g = torch.Generator().manual_seed(1)
    early = step_of(1000, 1)   # T = 1000's second-to-last reverse step: 1 - acp_t is tiny
    ring = [torch.randn(2000, 2, generator=g) for _ in range(2)]   # the sampler's size
    return [_case([0.0], [1.0], mid), _case([1.0], [0.0], mid),
            _case([0.5], [0.25], step_of(10, 5)),                   # the probe's, asked again
            _case([1.0], [0.0], step_of(1000, 500), "tensor", torch.float64),
            _case([1.0, -2.0], [0.5, 3.0], early), _case([1.0, -2.0], [0.5, 3.0], step_of(1000, 2)),
            _case([1.0, -2.0], [0.5, 3.0], step_of(1000, 999), "tensor"),
            StepCase(ring[0], ring[1], *schedule_values(early, "float", torch.float32), "float",
                 [early]),
            _sampler_batch()]


def _sampler_batch() -> StepCase:
    """A batch the size the chapter samples (256 ring points), each row at its own step of
    T = 100: the drawn cases stay small for speed, and a function must not be right on small
    inputs only."""
    g = torch.Generator().manual_seed(0)
    chosen = [step_of(100, int(t)) for t in torch.randint(0, 100, (256,), generator=g)]
    columns = [tensor([getattr(s, k) for s in chosen]).reshape(256, 1)
               for k in ("beta", "acp", "acp_prev")]
    return StepCase(torch.randn(256, 2, generator=g), torch.randn(256, 2, generator=g), *columns,
                "rows", chosen)


def _last_step_examples() -> list[StepCase]:
    step = Step(100, 0, 10591 / 2 ** 24, 1 - 10591 / 2 ** 24, 1.0)  # T = 100's beta_0, rounded
    return [_case([5.0], [1.0], step)]


def _linear_examples() -> list[tuple[StepCase, StepCase, float]]:
    zero = _case([0.0], [0.0], step_of(100, 50))
    big = _case([1e4], [-1e4], step_of(100, 50))
    return [(zero, zero, 2.0), (big, big, 2.0)]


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
             broadcasts, batch_cases(), batch_examples, share=0.5),
    Property("deterministic", "the same inputs give the same output", deterministic, cases(),
             lambda: [_case([1.0, -2.0], [0.5, 3.0], step_of(100, 50))], share=0.4),
    Property("leaves_inputs_unchanged", "leaves its inputs unchanged",
             GRADER.leaves_inputs_unchanged, st.one_of(cases(), batch_cases()),
             lambda: [_case([1.0, -2.0], [0.5, 3.0], step_of(100, 50), "tensor")]
             + batch_examples(), share=0.4),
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
    return diagnosis(GRADER, learner, failed, MISCONCEPTIONS, _point)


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
