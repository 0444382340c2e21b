"""ex3's grader: the behaviour of `forward_noise(x0, noise, acp)`.

The oracle is `reference.diffusion.q_sample`, evaluated in float64 on the same float32 numbers.
Feedback stays in the learner's terms: acp, the two coefficients observed (the output for
x0 = 1, noise = 0 and for x0 = 0, noise = 1), the values expected. It never prints the fixed
formula: this is a bug hunt. The cases, the tolerance and the coefficients' probe are
`graders.properties.forward_noise_cases`. Here: the checks (`PROPERTIES`), what the diagnosis
reads at one acp and the misconceptions it names (`MISCONCEPTIONS`, over the rows
graders/properties/common.py shares), the shipped bug's fingerprint (`untouched`), the
ladder's worked check, and the `SUITE` that EXERCISE["grader"] names.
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
from graders.properties.forward_noise_cases import (
    ACP_OPEN,
    GRADER,
    NAME,
    ONE_ACP,
    NoiseCase,
    batch_examples,
    cases,
    coefficient_line,
    coefficients,
    expected_coefficients,
    tolerance,
)
from graders.properties.numerics import (
    DTYPES,
    REL_TOL,
    as64,
    dtype_name,
    nearly,
    tensor,
    tensor_from,
    worst_excess,
)
from graders.properties.pair import call
from reference.diffusion import q_sample as reference_q_sample


# ---- the properties --------------------------------------------------------------------------
def returns_tensor(learner: RemoteFunction) -> None:
    fixed = [
        NoiseCase(torch.linspace(-1, 1, 10).reshape(5, 2), torch.linspace(2, -2, 10).reshape(5, 2),
             0.3, "float"),
        NoiseCase(torch.tensor([0.5, -1.5, 2.0], dtype=torch.float64),
             torch.tensor([1.0, 0.25, -0.5], dtype=torch.float64),
             torch.tensor(0.6, dtype=torch.float64), "tensor"),
    ]  # acp per row: the broadcasts check, which checks the output's shape and dtype too
    for case in fixed:
        out = call(learner, case)
        check_output(out, case.x0.shape, case.x0.dtype, NAME,
                     f"{case.inputs()} and {case.where()}")


def agrees_with_reference(learner: RemoteFunction, case: NoiseCase) -> None:
    out = call(learner, case)
    ref = reference_q_sample(case.x0.double(), case.noise.double(), as64(case.acp))
    check_output(out, ref.shape, case.x0.dtype, NAME, case.inputs())
    tol = tolerance(case.x0, case.noise)
    err = (out.detach().double() - ref).abs()
    i = worst_excess(err, tol)
    if i is None:
        return
    acp_here = float(torch.as_tensor(as64(case.acp)).broadcast_to(ref.shape)[i])
    line = coefficient_line(learner, acp_here)
    raise PropertyFailure(
        f"Smallest failing case found: {case.describe()}.\n"
        f"forward_noise gives {num(out[i])} at x0 = {num(case.x0[i])}, noise = "
        f"{num(case.noise[i])}, acp = {num(acp_here)}: that is not the forward process "
        f"(off by {err[i].item():.3g}; float32 rounding allows {tol[i].item():.2g})."
        + (f"\n{line}" if line else ""))


@st.composite
def endpoint_cases(draw: Any) -> NoiseCase:
    case = draw(cases(acp_values=st.sampled_from([1.0, 0.0]), forms=("float", "tensor")))
    return case


def endpoints(learner: RemoteFunction, case: NoiseCase) -> None:
    out = call(learner, case)
    acp = float(case.acp)
    want, what = (case.x0, "x0 itself (no noise added yet)") if acp == 1.0 else \
        (case.noise, "the noise itself (nothing of x0 left)")
    check_output(out, want.shape, want.dtype, NAME, case.inputs())
    tol = tolerance(case.x0, case.noise)
    err = (out.detach().double() - want.double()).abs()
    if bool((err <= tol).all()):
        return
    raise PropertyFailure(
        f"At acp = {num(acp)} forward_noise must return {what}.\nFor {case.describe()} it "
        f"returned {values(out)}, expected {values(want)}.")


@st.composite
def power_cases(draw: Any) -> tuple[torch.dtype, Any]:
    dtype = draw(st.sampled_from(DTYPES))
    acp = draw(ACP_OPEN)
    as_tensor = draw(st.booleans())
    return dtype, torch.tensor(acp, dtype=dtype) if as_tensor else acp


def unit_power(learner: RemoteFunction, case: tuple[torch.dtype, Any]) -> None:
    dtype, acp = case
    x0 = torch.tensor([1.0, 0.0], dtype=dtype)
    noise = torch.tensor([0.0, 1.0], dtype=dtype)
    out = learner(x0, noise, acp, describe=lambda: f"x0 = [1, 0], noise = [0, 1], acp = {num(acp)}")
    check_output(out, (2,), dtype, NAME, f"{dtype_name(dtype)} inputs of shape (2,)")
    a, b = (float(v) for v in out.detach().double().tolist())
    power = a * a + b * b
    if abs(power - 1.0) <= 4 * REL_TOL:
        return
    raise PropertyFailure(
        f"At acp = {num(acp)} ({dtype_name(dtype)}): with x0 = [1, 0] and noise = [0, 1] "
        f"forward_noise returns [{num(a)}, {num(b)}], so x0 is scaled by {num(a)} and the noise "
        f"by {num(b)}.\nThe squares of the two coefficients (the signal and the noise powers) "
        f"sum to {num(power)}, not 1: x_t would not keep unit variance.")


@st.composite
def linear_cases(draw: Any) -> tuple[NoiseCase, NoiseCase, float]:
    first = draw(cases(forms=ONE_ACP))
    shape, dtype = tuple(first.x0.shape), first.x0.dtype
    second = NoiseCase(tensor_from(draw, shape, dtype), tensor_from(draw, shape, dtype), first.acp,
                  first.form)
    scale = draw(st.sampled_from([2.0, -1.0, 0.5, -3.0]))
    return first, second, scale


def _agreement_examples() -> list[NoiseCase]:
    g = torch.Generator().manual_seed(1)
    return [NoiseCase(tensor([0.0]), tensor([1.0]), 0.5, "float"),
            NoiseCase(tensor([1.0]), tensor([0.0]), 0.25, "float"),
            NoiseCase(tensor([1.0]), tensor([0.5]), 0.5, "float"),     # the probe's, asked again
            NoiseCase(tensor([1.0, -2.0]), tensor([0.5, 3.0]), tensor(0.64), "tensor"),
            NoiseCase(tensor([1.0, -2.0], torch.float64), tensor([0.5, 3.0], torch.float64), 1e-6,
                 "float"),
            NoiseCase(tensor([1.0, -2.0], torch.float64), tensor([0.5, 3.0], torch.float64),
                 1.0 - 1e-6, "float"),
            # the size the chapter samples at (2,000 ring points): drawn cases stay small
            NoiseCase(torch.randn(2000, 2, generator=g), torch.randn(2000, 2, generator=g), 0.3,
                 "float")]


def _endpoint_examples() -> list[NoiseCase]:
    return [NoiseCase(tensor([2.0]), tensor([3.0]), 1.0, "float"),
            NoiseCase(tensor([2.0]), tensor([3.0]), 0.0, "float")]


def _linear_examples() -> list[tuple[NoiseCase, NoiseCase, float]]:
    zero = NoiseCase(tensor([0.0]), tensor([0.0]), 0.5, "float")
    big = NoiseCase(tensor([1e4]), tensor([-1e4]), 0.5, "float")
    return [(zero, zero, 2.0), (big, big, 2.0)]


def _unchanged_examples() -> list[NoiseCase]:
    return [NoiseCase(tensor([1.0, 2.0]), tensor([0.5, -0.5]), 0.5, "float"),
            NoiseCase(tensor([[1.0], [2.0]]), tensor([[0.5], [-0.5]]), tensor(0.3), "tensor")]


PROPERTIES = [
    Property("returns_tensor", "returns a tensor of the input's shape and dtype",
             returns_tensor, None),
    Property("agrees_with_reference", "agrees with the reference q_sample "
             "(shapes, dtypes, values up to 1e6, acp as a float or a 0-d tensor)",
             agrees_with_reference, cases(forms=ONE_ACP), _agreement_examples),
    # the same comparison, with acp given per row as the training loss gives it: a function
    # right for one acp at a time and wrong for a batch of them fails this check alone
    Property("broadcasts", "broadcasts acp given per row (a (B, 1) tensor), on batches up to "
             "the 256 rows training uses", agrees_with_reference, cases(forms=("rows",)),
             batch_examples, share=0.5),
    Property("endpoints", "acp = 1 gives x0, acp = 0 gives the noise", endpoints,
             endpoint_cases(), _endpoint_examples, share=0.4),
    Property("unit_power", "signal power + noise power = 1 for every acp in (0, 1)",
             unit_power, power_cases(), lambda: [(torch.float32, 0.5)]),
    Property("linear", "linear in (x0, noise)", GRADER.linear, linear_cases(), _linear_examples,
             share=0.5),
    Property("leaves_inputs_unchanged", "leaves its inputs unchanged",
             GRADER.leaves_inputs_unchanged, cases(forms=ONE_ACP), _unchanged_examples,
             share=0.4),
]


# ---- not attempted, and the misconceptions --------------------------------------------------
def probe(learner: RemoteFunction) -> Any:
    return learner(torch.tensor([1.0]), torch.tensor([0.5]), 0.5,
                   describe=lambda: "x0 = [1], noise = [0.5], acp = 0.5")


def untouched(learner: RemoteFunction) -> bool:
    """Still the shipped bug: coefficients sqrt(acp) and (1 - acp) at a few acp values."""
    for acp in (0.25, 0.5, 0.81):
        got = coefficients(learner, acp, torch.float32)
        if got is None or not (abs(got[0] - math.sqrt(acp)) <= 1e-6
                               and abs(got[1] - (1 - acp)) <= 1e-6):  # NaN compares False
            return False
    return True


@dataclasses.dataclass(frozen=True)
class Coefficients:
    """The learner's coefficients of x0 (a) and of the noise (b) at one acp, and the right ones."""
    a: float
    b: float
    want_a: float
    want_b: float
    acp: float

    @property
    def power(self) -> float:
        return self.a * self.a + self.b * self.b


def _power_message(s: Coefficients) -> str:
    which = ("the noise coefficient must keep x_t at unit variance" if nearly(s.a, s.want_a) else
             "only the noise coefficient carried the bug; the signal coefficient was right and "
             "must stay as it was" if nearly(s.b, s.want_b) else
             "neither coefficient is right any more")
    return f"signal and noise powers sum to {s.power:.3g} at acp = {num(s.acp)}, not 1: {which}."


def _point(seen: Observed) -> Coefficients | str | None:
    """The first of the grader's points where the coefficients are wrong (NO_ANSWER when the
    function gives no two numbers there; None when they are right at every one)."""
    for acp in GRADER.points:
        got = coefficients(seen.learner, acp)
        if got is None:
            return NO_ANSWER
        found = Coefficients(*got, *expected_coefficients(acp), acp)
        if not (nearly(found.a, found.want_a, 1e-6) and nearly(found.b, found.want_b, 1e-6)):
            return found
    return None


# What was seen, first match wins: the shared rows, then the coefficients at one acp.
MISCONCEPTIONS = (
    *SHARED_FIRST,
    at_point(lambda s: nearly(s.a, s.want_b) and nearly(s.b, s.want_a),
             "the two coefficients are swapped: acp is the share of the signal's power "
             "that is kept, so as acp → 1 the output must become x0."),
    at_point(lambda s: nearly(s.a, s.want_a) and nearly(s.b, -s.want_b),
             "the noise coefficient has the wrong sign: x_t is x0's share plus the given "
             "noise, and the sampler undoes exactly that."),
    at_point(lambda s: nearly(s.a, s.want_a, 1e-2) and nearly(s.b, s.want_b, 1e-2),
             lambda s: f"the coefficients are nearly right but not quite (at acp = "
                       f"{num(s.acp)}: x0 × {num(s.a)} against {num(s.want_a)}, noise × "
                       f"{num(s.b)} against {num(s.want_b)}): look for a small constant "
                       "added somewhere, or a computation at lower precision."),
    at_point(lambda s: nearly(s.a, s.want_a) and nearly(s.b, s.want_b ** 2)
             and not nearly(s.b, s.want_b),
             lambda s: f"the noise is scaled by its variance, 1 - acp, where its standard "
                       f"deviation belongs (a coefficient scales a standard deviation); "
                       f"so at acp = {num(s.acp)} x_t's variance is {s.power:.3g}, not "
                       "the 1 the denoiser's target and the sampler assume."),
    at_point(lambda s: not nearly(s.power, 1.0), _power_message),
    at_point(lambda s: not nearly(s.a, s.want_a),
             lambda s: f"the powers sum to 1 but the split is wrong: at acp = "
                       f"{num(s.acp)} x0 is scaled by {num(s.a)}, expected "
                       f"{num(s.want_a)}."),
    *SHARED_LAST,
    only_in(lambda acp: acp <= 1e-3, "acp near 0",
            "Near acp = 0 (the noisiest steps of a long schedule) the signal's share is small "
            "but not zero: look for a threshold or a clamp on acp, or a computation that loses "
            "it there."),
    only_in(lambda acp: acp >= 1 - 1e-3, "acp near 1",
            "Near acp = 1 (the first steps of a schedule) the noise's share is small but not "
            "zero: look for a threshold or a clamp on acp, or a computation that loses it "
            "there (1 - acp in float32 keeps few digits)."),
)


def diagnose(learner: RemoteFunction, failed: set[str]) -> list[str]:
    return diagnosis(GRADER, learner, failed, MISCONCEPTIONS, _point)


def worked_check(learner: RemoteFunction) -> str:
    """The ladder's last step: one input, what came back, and what the reference gives."""
    line = coefficient_line(learner, 0.5, expected=True)
    if not line:
        return ("forward_noise did not return two numbers for x0 = [1, 0], noise = [0, 1], "
                "acp = 0.5: make it return a tensor shaped like x0 first.")
    return ("Worked check: with x0 = [1, 0] and noise = [0, 1], forward_noise(x0, noise, acp) "
            "returns its two coefficients. " + line)


SUITE = Suite(
    function=NAME,
    params=GRADER.params,
    properties=PROPERTIES,
    probe=probe,
    diagnose=diagnose,
    worked=worked_check,
    untouched=untouched,
    not_attempted_text=(
        "Not attempted yet: forward_noise still behaves exactly like the version you were "
        "given, bug included. The checks below are your clues: which properties hold, which "
        "fail, and on what smallest input."),
)
