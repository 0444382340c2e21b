"""Generated inputs, float32-justified tolerances and the probes shared by the property graders.

Why these tolerances. The chapter computes in float32, whose unit roundoff is u = 2**-24
(about 6e-8): every float32 operation is exact up to a relative error u. Both graded functions
are weighted sums  w_a * a + w_b * b  with weights in [0, 1] computed from one to three
schedule numbers by a handful of operations (a square root, a subtraction from 1, a product, a
quotient). Any reasonable float32 evaluation therefore differs from the exact value by at most
a few u times |a| + |b| (each weight carries a few u of absolute error, each product and the
sum one more). The graders compare against the reference evaluated in float64 and allow

    K * u * (|a| + |b|)   with K = 32   (about 1.9e-6 relative to the inputs' size),

a wide margin over what a correct float32 or float64 implementation produces and several
orders of magnitude below what a wrong coefficient, a stray epsilon of 1e-6 or a dropped square
root produces on small inputs. Measured over 3000 generated cases per implementation (the
correct variants in exercises/solutions/): forward_noise implementations use at most 6 % of the
allowance (about 2 u); posterior-mean implementations written directly use at most 10 %, and
those that lean on the schedule identity (the denominator rebuilt as 1 - acp_prev * alpha_t,
the noise-prediction form) up to 59 %, most of it from the schedule's own float32 residual,
for which graders.properties.reverse_step_cases (its `tolerance`) adds its own allowance.

Generated values: elements are float32 numbers (so float64 cases hold exactly the same values)
in [-1e6, 1e6], which includes the large magnitudes that catch clamping, and excludes
subnormals and infinities (1e308-style extremes only test overflow, not the formula).
Schedule numbers (acp, beta) are float32 too, as the schedule stores them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from hypothesis import strategies as st

U32 = 2.0 ** -24
K_ROUNDING = 32
REL_TOL = K_ROUNDING * U32          # ~1.9e-6, see the module docstring
TINY = 1e-30                        # an absolute floor; no generated value is this small
MAX_MAGNITUDE = 1e6

ELEMENTS = st.floats(-MAX_MAGNITUDE, MAX_MAGNITUDE, allow_nan=False, allow_infinity=False,
                     allow_subnormal=False, width=32)
DTYPES = (torch.float32, torch.float64)
DTYPE_NAMES = {torch.float32: "float32", torch.float64: "float64"}


def dtype_name(dtype: torch.dtype) -> str:
    return DTYPE_NAMES.get(dtype, str(dtype).replace("torch.", ""))


@st.composite
def shapes(draw: Any, max_dims: int = 3) -> tuple[int, ...]:
    """1 to 3 dimensions, at most 9 elements: shapes matter to broadcasting, not size, and
    every generated element costs Hypothesis time inside the learner's budget."""
    ndim = draw(st.integers(1, max_dims))
    side = 3 if ndim <= 2 else 2
    return tuple(draw(st.integers(1, side)) for _ in range(ndim))


def tensor_from(draw: Any, shape: tuple[int, ...], dtype: torch.dtype,
                elements: st.SearchStrategy = ELEMENTS) -> torch.Tensor:
    n = math.prod(shape)
    # a fixed-size tuple, not st.lists(min_size=n, max_size=n): the same values, drawn about
    # twice as fast (no length bookkeeping), and the grading budget is mostly generation
    flat = draw(st.tuples(*[elements] * n))
    return torch.tensor(flat, dtype=dtype).reshape(shape)


def rows_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    """A per-row schedule tensor for x of `shape`: (rows, 1, ..., 1), as the training loss
    passes `sched.acp[t][:, None]`."""
    return (shape[0],) + (1,) * (len(shape) - 1)


def as64(value: Any) -> Any:
    """A schedule value (Python float or tensor) in float64, exactly."""
    if isinstance(value, torch.Tensor):
        return value.detach().to(torch.float64)
    return float(value)


def clone_args(args: tuple) -> tuple:
    return tuple(a.clone() if isinstance(a, torch.Tensor) else a for a in args)


def worst_excess(err: torch.Tensor, tol: torch.Tensor) -> tuple[int, ...] | None:
    """The element where the error exceeds its tolerance by the largest factor, or None when
    every element is within its tolerance."""
    if bool((err <= tol).all()):
        return None
    flat = int(torch.argmax((err / tol).reshape(-1)))
    index = []
    for size in reversed(err.shape):  # by hand: torch.unravel_index imports sympy (~0.8 s)
        flat, i = divmod(flat, size)
        index.append(i)
    return tuple(reversed(index))


def unit_responses(call: Callable[[], Any]) -> tuple[float, float] | None:
    """The two numbers `call()` returns when it feeds the learner's function a pair of unit
    inputs: its two coefficients, if the function is linear. None if it raises or returns
    anything but a tensor of two elements (the properties report that themselves)."""
    try:
        out = call()
    except Exception:
        return None
    if not isinstance(out, torch.Tensor) or out.numel() != 2:
        return None
    a, b = (float(v) for v in out.detach().reshape(-1).tolist())
    return a, b


def changed_argument(learner: Any, args: tuple, names: tuple[str, ...],
                     describe: Callable[[], str]) -> tuple[str, torch.Tensor, torch.Tensor] | None:
    """Call the learner once; the first tensor argument it modified in place, as (name,
    before, after), or None."""
    before = clone_args(args)
    learner(*args, describe=describe)
    for name, old, new in zip(names, before, args, strict=True):
        if isinstance(old, torch.Tensor) and not torch.equal(old, new):
            return name, old, new
    return None


def tensor(data: Any, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """A tensor for a hand-written example (float32 unless said otherwise)."""
    return torch.tensor(data, dtype=dtype)


def nearly(a: float, b: float, tol: float = 1e-5) -> bool:
    """a within tol of b: relative for |b| > 1, absolute below (diagnosing coefficients)."""
    return abs(a - b) <= tol * max(1.0, abs(b))
