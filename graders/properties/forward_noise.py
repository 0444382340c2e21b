"""ex3's grader: the behaviour of `forward_noise(x0, noise, acp)`.

The oracle is `reference.diffusion.q_sample`, evaluated in float64 on the same float32 numbers.
Feedback stays in the learner's terms: acp, the two coefficients observed (the output for
x0 = 1, noise = 0 and for x0 = 0, noise = 1), the values expected. It never prints the fixed
formula: this is a bug hunt.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator import LearnerProblem, RemoteFunction
from graders.properties.numerics import (
    DTYPES,
    REL_TOL,
    TINY,
    as64,
    changed_argument,
    clone_args,
    dtype_name,
    nearly,
    rows_shape,
    shapes,
    tensor,
    tensor_from,
    unit_responses,
    worst_excess,
)
from graders.properties.suite import (
    Misconception,
    Property,
    PropertyFailure,
    Suite,
    check_output,
    first_misconception,
    num,
    values,
)
from reference.diffusion import q_sample as reference_q_sample

NAME = "forward_noise"
ACP_FORMS = ("float", "tensor", "rows")   # Python float, 0-d tensor, one acp per row
# Every check but broadcasts takes one acp at a time, so that a function wrong only for a batch
# of them loses the rubric's batch item and keeps what it got right.
ONE_ACP = ("float", "tensor")
# acp uniform on [0, 1], and on a log scale near 0 (the early-noise range where the signal's
# share is tiny but not nothing: a long schedule's last steps) and near 1 (its first steps).
# Every value is a float32 one, so a float32 function is graded on what it was given.
_DECADES = st.floats(-8.0, -1.0)
ACP = st.one_of(st.floats(0.0, 1.0, allow_subnormal=False, width=32),
                _DECADES.map(lambda e: _float32(10.0 ** e)),
                _DECADES.map(lambda e: _float32(1.0 - 10.0 ** e)))
ACP_OPEN = st.floats(0.0, 1.0, exclude_min=True, exclude_max=True, allow_subnormal=False,
                     width=32)


def _float32(value: float) -> float:
    return struct.unpack("f", struct.pack("f", value))[0]


@dataclasses.dataclass
class Case:
    x0: torch.Tensor
    noise: torch.Tensor
    acp: Any              # Python float or tensor (0-d, or one value per row)
    form: str

    @property
    def args(self) -> tuple:
        return (self.x0, self.noise, self.acp)

    def acp_text(self) -> str:
        if self.form == "float":
            return f"acp = {num(self.acp)} (a Python float)"
        if self.form == "tensor":
            return f"acp = {num(self.acp)} (a 0-d {dtype_name(self.acp.dtype)} tensor)"
        return f"acp = {values(self.acp)} (a tensor of shape {tuple(self.acp.shape)}, one per row)"

    def describe(self) -> str:
        return (f"x0 = {values(self.x0)}, noise = {values(self.noise)}, {self.acp_text()}; "
                f"{dtype_name(self.x0.dtype)}, shape {tuple(self.x0.shape)}")

    def inputs(self) -> str:
        return f"{dtype_name(self.x0.dtype)} inputs of shape {tuple(self.x0.shape)}"


def _acp(draw: Any, form: str, shape: tuple[int, ...], dtype: torch.dtype,
         values_: st.SearchStrategy) -> Any:
    if form == "float":
        return draw(values_)
    if form == "tensor":
        return torch.tensor(draw(values_), dtype=dtype)
    return tensor_from(draw, rows_shape(shape), dtype, values_)


@st.composite
def cases(draw: Any, acp_values: st.SearchStrategy = ACP, forms: tuple = ACP_FORMS) -> Case:
    dtype = draw(st.sampled_from(DTYPES))
    form = draw(st.sampled_from(forms))
    shape = draw(shapes())
    x0 = tensor_from(draw, shape, dtype)
    noise = tensor_from(draw, shape, dtype)
    return Case(x0, noise, _acp(draw, form, shape, dtype, acp_values), form)


def call(learner: RemoteFunction, case: Case) -> Any:
    """The learner's output on copies of the case's tensors: a function that modifies its
    inputs is caught by leaves_inputs_unchanged alone, and every other check still compares
    against the inputs as they were."""
    return learner(*clone_args(case.args), describe=case.describe)


def tolerance(*tensors: torch.Tensor) -> torch.Tensor:
    """REL_TOL times the size of the inputs, elementwise (see graders.properties.numerics)."""
    total = sum(t.detach().to(torch.float64).abs() for t in tensors)
    return REL_TOL * total + TINY


def coefficients(learner: RemoteFunction, acp: float,
                 dtype: torch.dtype = torch.float64) -> tuple[float, float] | None:
    """(signal, noise) coefficients of the learner's function at this acp: its output for
    x0 = 1, noise = 0 and for x0 = 0, noise = 1 (meaningful when it is linear)."""
    return unit_responses(lambda: learner(
        torch.tensor([1.0, 0.0], dtype=dtype), torch.tensor([0.0, 1.0], dtype=dtype), acp,
        describe=lambda: f"x0 = [1, 0], noise = [0, 1], acp = {num(acp)}"))


def expected_coefficients(acp: float) -> tuple[float, float]:
    out = reference_q_sample(torch.tensor([1.0, 0.0], dtype=torch.float64),
                             torch.tensor([0.0, 1.0], dtype=torch.float64), float(acp))
    return float(out[0]), float(out[1])


def coefficient_line(learner: RemoteFunction, acp: float, expected: bool = False) -> str:
    """The learner's two coefficients at this acp; with `expected`, the right ones beside them
    (the ladder's worked check only: a bug hunt's first report never gives the answer)."""
    got = coefficients(learner, acp)
    if got is None:
        return ""
    if not expected:
        return (f"At acp = {num(acp)} your function scales x0 by {num(got[0])} and the noise "
                f"by {num(got[1])}.")
    want = expected_coefficients(acp)
    return (f"At acp = {num(acp)} your coefficients are: x0 × {num(got[0])} (expected "
            f"{num(want[0])}), noise × {num(got[1])} (expected {num(want[1])}).")


def worked_check(learner: RemoteFunction) -> str:
    """The ladder's last step: one input, what came back, and what the reference gives."""
    line = coefficient_line(learner, 0.5, expected=True)
    if not line:
        return ("forward_noise did not return two numbers for x0 = [1, 0], noise = [0, 1], "
                "acp = 0.5: make it return a tensor shaped like x0 first.")
    return ("Worked check: with x0 = [1, 0] and noise = [0, 1], forward_noise(x0, noise, acp) "
            "returns its two coefficients. " + line)


# ---- the properties --------------------------------------------------------------------------
def returns_tensor(learner: RemoteFunction) -> None:
    fixed = [
        Case(torch.linspace(-1, 1, 10).reshape(5, 2), torch.linspace(2, -2, 10).reshape(5, 2),
             0.3, "float"),
        Case(torch.tensor([0.5, -1.5, 2.0], dtype=torch.float64),
             torch.tensor([1.0, 0.25, -0.5], dtype=torch.float64),
             torch.tensor(0.6, dtype=torch.float64), "tensor"),
    ]  # acp per row: the broadcasts check, which checks the output's shape and dtype too
    for case in fixed:
        out = call(learner, case)
        check_output(out, case.x0.shape, case.x0.dtype, NAME,
                     f"{case.inputs()} and {case.acp_text()}")


def agrees_with_reference(learner: RemoteFunction, case: Case) -> None:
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
def endpoint_cases(draw: Any) -> Case:
    case = draw(cases(acp_values=st.sampled_from([1.0, 0.0]), forms=("float", "tensor")))
    return case


def endpoints(learner: RemoteFunction, case: Case) -> None:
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
def linear_cases(draw: Any) -> tuple[Case, Case, float]:
    first = draw(cases(forms=ONE_ACP))
    shape, dtype = tuple(first.x0.shape), first.x0.dtype
    second = Case(tensor_from(draw, shape, dtype), tensor_from(draw, shape, dtype), first.acp,
                  first.form)
    scale = draw(st.sampled_from([2.0, -1.0, 0.5, -3.0]))
    return first, second, scale


def linear(learner: RemoteFunction, drawn: tuple[Case, Case, float]) -> None:
    first, second, scale = drawn
    both = Case(first.x0 + second.x0, first.noise + second.noise, first.acp, first.form)
    scaled = Case(scale * first.x0, scale * first.noise, first.acp, first.form)
    outs = []
    for case in (first, second, both, scaled):
        out = call(learner, case)
        check_output(out, case.x0.shape, case.x0.dtype, NAME, case.inputs())
        outs.append(out.detach().double())
    f1, f2, f12, fs = outs
    tol = 3 * tolerance(first.x0, second.x0, first.noise, second.noise)
    if (i := worst_excess((f12 - (f1 + f2)).abs(), tol)) is not None:
        raise PropertyFailure(
            f"forward_noise is not linear in (x0, noise) at {first.acp_text()}: "
            f"at element {i}, f(x0 + y0, n + m) = {num(f12[i])} but f(x0, n) + f(y0, m) = "
            f"{num(f1[i])} + {num(f2[i])} = {num(f1[i] + f2[i])}\n(x0 = {num(first.x0[i])}, "
            f"y0 = {num(second.x0[i])}, n = {num(first.noise[i])}, m = {num(second.noise[i])}; "
            f"{dtype_name(first.x0.dtype)}). x_t is a weighted sum of x0 and the noise, nothing "
            "else: no constant, no clipping, no other function of the values.")
    tol = 3 * abs(scale) * tolerance(first.x0, first.noise)
    if (i := worst_excess((fs - scale * f1).abs(), tol)) is not None:
        raise PropertyFailure(
            f"forward_noise does not scale with its inputs at {first.acp_text()}: at element {i},"
            f" f({num(scale)}·x0, {num(scale)}·noise) = {num(fs[i])} but {num(scale)}·f(x0, "
            f"noise) = {num(scale * f1[i])}\n(x0 = {num(first.x0[i])}, noise = "
            f"{num(first.noise[i])}; {dtype_name(first.x0.dtype)}).")


def leaves_inputs_unchanged(learner: RemoteFunction, case: Case) -> None:
    changed = changed_argument(learner, case.args, ("x0", "noise", "acp"), case.describe)
    if changed is not None:
        name, old, new = changed
        raise PropertyFailure(
            f"forward_noise changed its argument {name} in place: before the call "
            f"{values(old)}, after it {values(new)} (for {case.describe()}).\nThe training "
            "loop reuses x0 and the noise after noising them: compute a new tensor "
            "(x0 * c), do not modify the inputs (x0.mul_(c), x0 *= c).")


def _agreement_examples() -> list[Case]:
    g = torch.Generator().manual_seed(1)
    return [Case(tensor([0.0]), tensor([1.0]), 0.5, "float"),
            Case(tensor([1.0]), tensor([0.0]), 0.25, "float"),
            Case(tensor([1.0]), tensor([0.5]), 0.5, "float"),     # the probe's, asked again
            Case(tensor([1.0, -2.0]), tensor([0.5, 3.0]), tensor(0.64), "tensor"),
            Case(tensor([1.0, -2.0], torch.float64), tensor([0.5, 3.0], torch.float64), 1e-6,
                 "float"),
            Case(tensor([1.0, -2.0], torch.float64), tensor([0.5, 3.0], torch.float64),
                 1.0 - 1e-6, "float"),
            # the size the chapter samples at (2,000 ring points): drawn cases stay small
            Case(torch.randn(2000, 2, generator=g), torch.randn(2000, 2, generator=g), 0.3,
                 "float")]


def _batch_examples() -> list[Case]:
    f64 = torch.float64
    return [Case(tensor([[1.0], [2.0]], f64), tensor([[0.5], [-1.0]], f64),
                 tensor([[0.25], [0.64]], f64), "rows"),
            _training_batch()]


def _training_batch() -> Case:
    """A batch the size the chapter trains with (256 ring points, one acp per row): the drawn
    cases stay small for speed, and a function must not be right on small inputs only."""
    g = torch.Generator().manual_seed(0)
    return Case(torch.randn(256, 2, generator=g), torch.randn(256, 2, generator=g),
                torch.rand(256, 1, generator=g), "rows")


def _endpoint_examples() -> list[Case]:
    return [Case(tensor([2.0]), tensor([3.0]), 1.0, "float"),
            Case(tensor([2.0]), tensor([3.0]), 0.0, "float")]


def _linear_examples() -> list[tuple[Case, Case, float]]:
    zero = Case(tensor([0.0]), tensor([0.0]), 0.5, "float")
    big = Case(tensor([1e4]), tensor([-1e4]), 0.5, "float")
    return [(zero, zero, 2.0), (big, big, 2.0)]


def _unchanged_examples() -> list[Case]:
    return [Case(tensor([1.0, 2.0]), tensor([0.5, -0.5]), 0.5, "float"),
            Case(tensor([[1.0], [2.0]]), tensor([[0.5], [-0.5]]), tensor(0.3), "tensor")]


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
             _batch_examples, share=0.5),
    Property("endpoints", "acp = 1 gives x0, acp = 0 gives the noise", endpoints,
             endpoint_cases(), _endpoint_examples, share=0.4),
    Property("unit_power", "signal power + noise power = 1 for every acp in (0, 1)",
             unit_power, power_cases(), lambda: [(torch.float32, 0.5)]),
    Property("linear", "linear in (x0, noise)", linear, linear_cases(), _linear_examples,
             share=0.5),
    Property("leaves_inputs_unchanged", "leaves its inputs unchanged",
             leaves_inputs_unchanged, cases(forms=ONE_ACP), _unchanged_examples, share=0.4),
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


# What a wrong pair of coefficients most likely means, first match wins.
MISCONCEPTIONS = (
    Misconception(lambda s: nearly(s.a, s.want_b) and nearly(s.b, s.want_a),
                  "the two coefficients are swapped: acp is the share of the signal's power "
                  "that is kept, so as acp → 1 the output must become x0."),
    Misconception(lambda s: nearly(s.a, s.want_a) and nearly(s.b, -s.want_b),
                  "the noise coefficient has the wrong sign: x_t is x0's share plus the given "
                  "noise, and the sampler undoes exactly that."),
    Misconception(lambda s: nearly(s.a, s.want_a, 1e-2) and nearly(s.b, s.want_b, 1e-2),
                  lambda s: f"the coefficients are nearly right but not quite (at acp = "
                            f"{num(s.acp)}: x0 × {num(s.a)} against {num(s.want_a)}, noise × "
                            f"{num(s.b)} against {num(s.want_b)}): look for a small constant "
                            "added somewhere, or a computation at lower precision."),
    Misconception(lambda s: nearly(s.a, s.want_a) and nearly(s.b, s.want_b ** 2)
                  and not nearly(s.b, s.want_b),
                  lambda s: f"the noise is scaled by its variance, 1 - acp, where its standard "
                            f"deviation belongs (a coefficient scales a standard deviation); "
                            f"so at acp = {num(s.acp)} x_t's variance is {s.power:.3g}, not "
                            "the 1 the denoiser's target and the sampler assume."),
    Misconception(lambda s: not nearly(s.power, 1.0), _power_message),
    Misconception(lambda s: not nearly(s.a, s.want_a),
                  lambda s: f"the powers sum to 1 but the split is wrong: at acp = "
                            f"{num(s.acp)} x0 is scaled by {num(s.a)}, expected "
                            f"{num(s.want_a)}."),
)


def diagnose(learner: RemoteFunction, failed: set[str]) -> list[str]:
    if "leaves_inputs_unchanged" in failed:
        x0, noise = torch.tensor([1.0, 2.0]), torch.tensor([0.5, -0.5])
        try:
            learner(x0, noise, 0.5, describe=lambda: "x0 = [1, 2], noise = [0.5, -0.5], acp = 0.5")
        except LearnerProblem:
            pass
        if x0.tolist() != [1.0, 2.0] or noise.tolist() != [0.5, -0.5]:
            return ["it modifies its inputs in place; the values may be right, but the "
                    "caller's x0 and noise are overwritten."]
    if "returns_tensor" in failed and not {"agrees_with_reference", "linear"} & failed:
        return []  # the contract message says it all

    def at(x0: float, noise: float, acp: float = 0.5) -> float | None:
        out = learner(torch.tensor([x0], dtype=torch.float64),
                      torch.tensor([noise], dtype=torch.float64), acp,
                      describe=lambda: f"x0 = [{num(x0)}], noise = [{num(noise)}], "
                                       f"acp = {num(acp)}")
        return float(out) if isinstance(out, torch.Tensor) and out.numel() == 1 else None

    first, again = coefficients(learner, 0.5), coefficients(learner, 0.5)
    if first is not None and again is not None and not all(
            a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(first, again, strict=True)):
        return ["forward_noise gives different results for the same inputs: it must use the "
                "noise it is given, not draw new random numbers."]
    offset = at(0.0, 0.0)
    if offset is not None and offset != 0.0:
        return [f"forward_noise(x0 = 0, noise = 0) returns {num(offset)}, not 0: something is "
                "added that does not come from x0 or the noise."]
    big, small = at(1e4, 0.0), at(1.0, 0.0)
    if big is not None and small is not None and not nearly(big, 1e4 * small):
        return [f"large inputs do not come back in proportion (at acp = 0.5, x0 = 1 gives "
                f"{num(small)} but x0 = 10000 gives {num(big)}): the forward process has no "
                "clipping; only the data, not x_t, lie in a small range."]
    if "broadcasts" in failed and "agrees_with_reference" not in failed:
        # seen, not guessed: right for one acp at a time, wrong for a batch of them
        return ["it is right for one acp at a time but not for a tensor of acp values (one "
                "per row, as the training loss passes them): use operations that work on "
                "tensors elementwise (** 0.5 or torch.sqrt), not math.sqrt, float() or "
                ".item(), and no branch on the value of acp."]
    for acp in (0.5, 0.2, 0.999):
        got = coefficients(learner, acp)
        if got is None:
            return []
        seen = Coefficients(*got, *expected_coefficients(acp), acp)
        if not (nearly(seen.a, seen.want_a, 1e-6) and nearly(seen.b, seen.want_b, 1e-6)):
            found = first_misconception(MISCONCEPTIONS, seen)
            return [found] if found else []
    return []


SUITE = Suite(
    function=NAME,
    params=("x0", "noise", "acp"),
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
