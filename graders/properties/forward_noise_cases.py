"""What ex3's grader asks `forward_noise(x0, noise, acp)` and what it accepts: the values of
acp drawn (uniform, and on a log scale near 0 and near 1), the cases, the tolerance, and the
function as a weighted sum of (x0, noise) (`ForwardNoise`, `GRADER`), with its two
coefficients in the learner's terms (`coefficients`, `coefficient_line`). The checks, the
diagnosis and the SUITE are `graders.properties.forward_noise`.
"""

from __future__ import annotations

import dataclasses
import struct
from typing import Any

import torch
from hypothesis import strategies as st

from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import num, values
from graders.properties.numerics import (
    DTYPES,
    REL_TOL,
    TINY,
    as64,
    dtype_name,
    rows_shape,
    shapes,
    tensor,
    tensor_from,
)
from graders.properties.pair import PairCase, PairGrader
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
    """forward_noise as a weighted sum of (x0, noise): what graders.properties.pair needs."""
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
        return batch_examples()[0]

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


def batch_examples() -> list[NoiseCase]:
    """Batches with one acp per row: the broadcasts check's explicit cases; the first is the
    batch the diagnosis asks row by row (`ForwardNoise.small_batch`)."""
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
