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
    as64,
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
class NoiseCase(PairCase):
    names = ("x0", "noise")
    x0: torch.Tensor
    noise: torch.Tensor
    acp: Any              # Python float or tensor (0-d, or one value per row)
    form: str

    @property
    def args(self) -> tuple:
        return (self.x0, self.noise, self.acp)

    def where(self) -> str:
        if self.form == "float":
            return f"acp = {num(self.acp)} (a Python float)"
        if self.form == "tensor":
            return f"acp = {num(self.acp)} (a 0-d {dtype_name(self.acp.dtype)} tensor)"
        return f"acp = {values(self.acp)} (a tensor of shape {tuple(self.acp.shape)}, one per row)"

    def with_pair(self, x0: torch.Tensor, noise: torch.Tensor) -> NoiseCase:
        return NoiseCase(x0, noise, self.acp, self.form)

    def alone(self, row: int) -> NoiseCase:
        acp = self.acp
        if isinstance(acp, torch.Tensor):
            acp = float(acp.reshape(-1)[row]) if acp.dim() else float(acp)
        return NoiseCase(self.x0[row:row + 1], self.noise[row:row + 1], acp, "float")


def _acp(draw: Any, form: str, shape: tuple[int, ...], dtype: torch.dtype,
         values_: st.SearchStrategy) -> Any:
    if form == "float":
        return draw(values_)
    if form == "tensor":
        return torch.tensor(draw(values_), dtype=dtype)
    return tensor_from(draw, rows_shape(shape), dtype, values_)


@st.composite
def cases(draw: Any, acp_values: st.SearchStrategy = ACP, forms: tuple = ACP_FORMS) -> NoiseCase:
    dtype = draw(st.sampled_from(DTYPES))
    form = draw(st.sampled_from(forms))
    shape = draw(shapes())
    x0 = tensor_from(draw, shape, dtype)
    noise = tensor_from(draw, shape, dtype)
    return NoiseCase(x0, noise, _acp(draw, form, shape, dtype, acp_values), form)


def tolerance(*tensors: torch.Tensor) -> torch.Tensor:
    """REL_TOL times the size of the inputs, elementwise (see graders.properties.numerics)."""
    total = sum(t.detach().to(torch.float64).abs() for t in tensors)
    return REL_TOL * total + TINY


class ForwardNoise(PairGrader):
    """forward_noise as a weighted sum of (x0, noise): what graders.properties.common needs."""
    function = NAME
    params = ("x0", "noise", "acp")
    short, others, spoken = ("x0", "n"), ("y0", "m"), ("x0", "the noise")
    schedule = "acp"
    weights = "coefficients"
    weighted_sum = ("x_t is a weighted sum of x0 and the noise, nothing else: no constant, no "
                    "clipping, no other function of the values.")
    keep_inputs = ("The training loop reuses x0 and the noise after noising them: compute a new "
                   "tensor (x0 * c), do not modify the inputs (x0.mul_(c), x0 *= c).")
    overwritten = "the caller's x0 and noise"
    no_randomness = "it must use the noise it is given, not draw new random numbers."
    no_clipping = ("the forward process has no clipping; only the data, not x_t, lie in a small "
                   "range.")
    batch_note = ("it is right for one acp at a time but not for a tensor of acp values (one "
                  "per row, as the training loss passes them): use operations that work on "
                  "tensors elementwise (** 0.5 or torch.sqrt), not math.sqrt, float() or "
                  ".item(), and no branch on the value of acp.")
    sweep_word = "values of acp"
    mid, points = 0.5, (0.5, 0.2, 0.999)
    unit_pair = ([1.0, 0.0], [0.0, 1.0])

    def case(self, a: torch.Tensor, b: torch.Tensor, where: Any, form: str) -> NoiseCase:
        acp = where if form == "float" else torch.tensor(where, dtype=a.dtype)
        return NoiseCase(a, b, acp, form)

    def reference(self, case: NoiseCase) -> torch.Tensor:
        return reference_q_sample(case.x0.double(), case.noise.double(), as64(case.acp))

    def tolerance(self, case: NoiseCase) -> torch.Tensor:
        return tolerance(case.x0, case.noise)

    def where_text(self, where: Any) -> str:
        return f"acp = {num(where)}"

    def small_batch(self) -> NoiseCase:
        return _batch_examples()[0]

    def big_point(self) -> float:
        return 0.3

    def sweep(self) -> list[float]:
        """acp on a log scale towards 0 and towards 1, and a few in between."""
        return ([_float32(10.0 ** -k) for k in range(1, 9)] + [0.2, 0.5, 0.8]
                + [_float32(1 - 10.0 ** -k) for k in range(1, 8)])

    def points_text(self, points: list[float]) -> str:
        return "acp = " + ", ".join(_acp_text(a) for a in points)

    def line_at(self, learner: RemoteFunction, where: float) -> str:
        return coefficient_line(learner, where, expected=True)


GRADER = ForwardNoise()


def coefficients(learner: RemoteFunction, acp: float,
                 dtype: torch.dtype = torch.float64) -> tuple[float, float] | None:
    """(signal, noise) coefficients of the learner's function at this acp: its output for
    x0 = 1, noise = 0 and for x0 = 0, noise = 1 (meaningful when it is linear)."""
    return GRADER.responses(learner, acp, dtype)


def expected_coefficients(acp: float) -> tuple[float, float]:
    return GRADER.expected(float(acp))


def _acp_text(acp: float) -> str:
    """acp near 1 as 1 - its distance from 1 (six digits of 0.9999999 read as 1)."""
    return f"1 - {num(1 - acp)}" if acp > 0.999 else num(acp)


def coefficient_line(learner: RemoteFunction, acp: float, expected: bool = False) -> str:
    """The learner's two coefficients at this acp; with `expected`, the right ones beside them
    (the ladder's worked check only: a bug hunt's first report never gives the answer)."""
    got = coefficients(learner, acp)
    if got is None:
        return ""
    if not expected:
        return (f"At acp = {_acp_text(acp)} your function scales x0 by {num(got[0])} and the noise "
                f"by {num(got[1])}.")
    want = expected_coefficients(acp)
    return (f"At acp = {_acp_text(acp)} your coefficients are: x0 × {num(got[0])} (expected "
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


def _batch_examples() -> list[NoiseCase]:
    f64 = torch.float64
    return [NoiseCase(tensor([[1.0], [2.0]], f64), tensor([[0.5], [-1.0]], f64),
                 tensor([[0.25], [0.64]], f64), "rows"),
            _training_batch()]


def _training_batch() -> NoiseCase:
    """A batch the size the chapter trains with (256 ring points, one acp per row): the drawn
    cases stay small for speed, and a function must not be right on small inputs only."""
    g = torch.Generator().manual_seed(0)
    return NoiseCase(torch.randn(256, 2, generator=g), torch.randn(256, 2, generator=g),
                torch.rand(256, 1, generator=g), "rows")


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
             _batch_examples, share=0.5),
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
    return GRADER.diagnose(learner, failed, MISCONCEPTIONS, _point)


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
