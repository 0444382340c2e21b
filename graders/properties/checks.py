"""What a property suite is made of, and what a failing check says.

A suite (`Suite`, one per graded function: `graders.properties.forward_noise`, `reverse_step`,
`agreement`) lists `Property` objects. A property's check raises `PropertyFailure`, whose text
is what the learner reads; `GraderBug` is the grader's own failure, reported as state "error",
never as the learner's. The words of those messages are shared here too: `num` and `values`
show a number and a tensor as a learner reads them, and `check_output` is the contract every
graded function shares. Running a suite is `graders.properties.suite`; the result it builds,
`graders.properties.report`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from hypothesis import strategies as st

from graders.evaluator.remote import RemoteFunction, Returned


class PropertyFailure(Exception):
    """The learner's function violates a property; `str()` is the learner-facing message."""


class GraderBug(Exception):
    """The grader itself failed: reported as state "error", never as a learner failure."""


@dataclasses.dataclass
class Property:
    key: str                           # stable id, e.g. "agrees_with_reference"
    title: str                         # what the learner reads, e.g. "agrees with the reference"
    check: Callable[..., None]         # check(learner, case) raises PropertyFailure
    cases: st.SearchStrategy | None    # None: check(learner) runs once, no generated case
    examples: Callable[[], list] | None = None   # explicit cases tried before generated ones
    share: float = 1.0                 # of the profile's examples: structural checks need fewer


@dataclasses.dataclass
class Suite:
    function: str
    params: tuple[str, ...]
    properties: list[Property]
    probe: Callable[[RemoteFunction], Any]                        # one plain call
    diagnose: Callable[[RemoteFunction, set[str]], list[str]]     # misconceptions
    untouched: Callable[[RemoteFunction], bool] | None = None     # still the shipped bug
    not_attempted_text: str = ""
    worked: Callable[[RemoteFunction], str] | None = None         # the ladder's last step


# ---- formatting helpers shared by the suites ------------------------------------------------
def num(x: float) -> str:
    """A number as a learner reads it: 6 significant digits."""
    x = float(x)
    if math.isnan(x) or math.isinf(x):
        return str(x)
    return f"{x:.6g}"


def values(t: Any, limit: int = 6) -> str:
    """A tensor's values, at most `limit` of them, as a flat list."""
    flat = t.detach().reshape(-1).tolist()
    shown = ", ".join(num(v) for v in flat[:limit])
    return f"[{shown}{', …' if len(flat) > limit else ''}]"


def check_output(out: Any, shape: Sequence[int], dtype: Any, name: str, inputs: str) -> None:
    """The contract every graded function shares: a tensor of the expected shape and dtype,
    finite when its inputs are."""
    import torch
    if isinstance(out, Returned) and out.is_tensor:  # not a dense real CPU tensor
        if tuple(out.shape) != tuple(shape):
            raise PropertyFailure(f"{name} returned shape {tuple(out.shape)} for {inputs}; "
                                  f"expected shape {tuple(shape)}")
        if (out.layout, out.device) != ("strided", "cpu"):
            raise PropertyFailure(f"{name} returned a {out.layout} tensor on {out.device} for "
                                  f"{inputs}; return an ordinary (dense) CPU tensor like its "
                                  "inputs")
        raise PropertyFailure(f"{name} returned a {out.dtype} tensor for {inputs}; expected "
                              f"{str(dtype).replace('torch.', '')} (keep the inputs' dtype)")
    if not isinstance(out, torch.Tensor):
        what = out.text if isinstance(out, Returned) else f"{type(out).__name__} ({_short(out)})"
        raise PropertyFailure(f"{name} returned {what} for {inputs}; it must return a torch "
                              "tensor")
    if tuple(out.shape) != tuple(shape):
        raise PropertyFailure(f"{name} returned shape {tuple(out.shape)} for {inputs}; "
                              f"expected shape {tuple(shape)}")
    if out.dtype != dtype:
        raise PropertyFailure(f"{name} returned {str(out.dtype).replace('torch.', '')} for "
                              f"{inputs}; expected {str(dtype).replace('torch.', '')} (keep "
                              "the inputs' dtype)")
    if out.is_complex() or not bool(torch.isfinite(out).all()):
        bad = int((~torch.isfinite(out)).sum()) if not out.is_complex() else out.numel()
        raise PropertyFailure(f"{name} returned {bad} non-finite value(s) (NaN or inf) for "
                              f"finite {inputs}: {values(out)}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
