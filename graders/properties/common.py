"""The diagnosis both property graders share (`forward_noise.py`, ex3; `reverse_step.py`, ex4),
once: what is seen of a weighted sum of two tensors (graders/properties/pair.py), and the rows
that name its misconceptions.

Diagnosis is a table: each misconception is one `Misconception` row, a pattern over what was
seen of the learner's function (`Observed`: each probe asked at most once, when a row first
needs it) and the message that names it. The first row that matches names the misconception;
a row with an empty message stops the search and names none (what was seen explains nothing
further). A pattern is a fact seen, never a guess from which checks failed: "right for each
row alone, wrong for the same rows as a batch", not "broadcasts failed". `SHARED_FIRST` and
`SHARED_LAST` are the rows both graders use around their own rows on the weights at one point;
`diagnose` asks a grader's table.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import torch

from graders.evaluator.errors import LearnerProblem
from graders.evaluator.remote import RemoteFunction
from graders.properties.checks import num
from graders.properties.numerics import dtype_name, nearly, tensor
from graders.properties.pair import PairCase, PairGrader, call

BIG_ROWS = 2000        # the size the chapter samples at: drawn cases stay small for speed
ROWS_ASKED_ALONE = 8   # rows of a wrong big batch asked again one at a time
CLIPPED = 1e-2         # x0 = 10000 off proportion by more than this share: not rounding


# ---- the diagnosis table ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Misconception:
    """One row of a diagnosis table: when `seen` matches the pattern, the message names the
    likely misconception ("" : stop, name none). A new misconception is one new row."""
    pattern: Callable[[Any], bool]
    message: str | Callable[[Any], str]

    def text(self, seen: Any) -> str:
        return self.message(seen) if callable(self.message) else self.message


def first_misconception(table: Sequence[Misconception], seen: Any) -> str | None:
    """The message of the first row whose pattern matches `seen` (None when none does, or
    when the first that does is a stop row)."""
    for row in table:
        if row.pattern(seen):
            return row.text(seen) or None
    return None


def at_point(pattern: Callable[[Any], bool],
             message: str | Callable[[Any], str]) -> Misconception:
    """A grader's row on the weights it saw at one point (`Observed.point`): matches only when
    the weights there are wrong and the pattern fits them."""
    def fits(seen: Observed) -> bool:
        return seen.point is not None and seen.point is not NO_ANSWER and pattern(seen.point)

    return Misconception(fits, (lambda s: message(s.point)) if callable(message) else message)


# Observed.point when there is nothing to read at the point: no two numbers came back, or the
# grader's checks do not contradict them
NO_ANSWER = "no answer"


class Observed:
    """What the diagnosis has seen of the learner's function. Each probe is asked once, when a
    row's pattern first needs it, so a row listed late costs no calls when an earlier matches."""

    def __init__(self, grader: PairGrader, learner: RemoteFunction, failed: set[str],
                 point: Callable[[Observed], Any]) -> None:
        self.grader, self.learner, self.failed, self._point = grader, learner, failed, point
        self._big: dict[str, list[int] | None] = {}

    def scalar(self, a: float, b: float) -> float | None:
        """The output for the one-element float64 pair (a, b) at the grader's first point, if
        it is one number (of any dtype: what is seen here is its value)."""
        case = self.grader.case(tensor([a], torch.float64), tensor([b], torch.float64),
                                self.grader.mid, "float")
        out = call(self.learner, case)
        return float(out) if isinstance(out, torch.Tensor) and out.numel() == 1 else None

    @functools.cached_property
    def point(self) -> Any:
        """The grader's own view of the weights at its point(s): None when they are right,
        NO_ANSWER when there are none, else what its rows read."""
        return self._point(self)

    @functools.cached_property
    def in_place(self) -> bool:
        a, b = tensor([1.0, 2.0]), tensor([0.5, -0.5])
        try:
            self.learner(*self.grader.case(a, b, self.grader.mid, "float").args,
                         describe=lambda: f"{self.grader.params[0]} = [1, 2], "
                                          f"{self.grader.params[1]} = [0.5, -0.5]")
        except LearnerProblem:
            pass
        return a.tolist() != [1.0, 2.0] or b.tolist() != [0.5, -0.5]

    @functools.cached_property
    def forms(self) -> tuple[str, str] | None:
        """(the form that is right, the one that is not) when a Python-float schedule and a
        0-d tensor one are answered differently: at every one of the grader's points on a
        small input, or (both right there) on the BIG_ROWS-point batch. None otherwise."""
        g = self.grader
        small = [(g.right(self.learner, g.unit(p, "float")),
                  g.right(self.learner, g.unit(p, "tensor"))) for p in g.points]
        if all(f != t for f, t in small) and len({f for f, _ in small}) == 1:
            return ("float", "tensor") if small[0][0] else ("tensor", "float")
        if not all(f and t for f, t in small):
            return None
        f, t = self.big_right("float"), self.big_right("tensor")
        if f == t:
            return None
        return ("float", "tensor") if f else ("tensor", "float")

    def big(self, form: str) -> PairCase:
        g = self.grader
        gen = torch.Generator().manual_seed(1)
        a, b = (torch.randn(BIG_ROWS, 2, generator=gen) for _ in range(2))
        return g.case(a, b, g.big_point(), form)

    def big_wrong_rows(self, form: str) -> list[int] | None:
        if form not in self._big:
            self._big[form] = self.grader.wrong_rows(self.learner, self.big(form))
        return self._big[form]

    def big_right(self, form: str) -> bool:
        return self.big_wrong_rows(form) == []

    @functools.cached_property
    def size_dependent(self) -> tuple[int, int] | None:
        """(rows asked alone, rows wrong) when the BIG_ROWS-point batch is wrong in both
        forms while each of its first wrong rows, asked alone, is right: the answer depends
        on the input's size."""
        wrong = self.big_wrong_rows("float")
        if not wrong or self.big_right("tensor"):
            return None
        case = self.big("float")
        asked = wrong[:ROWS_ASKED_ALONE]
        if all(self.grader.right(self.learner, case.alone(i)) for i in asked):
            return len(asked), len(wrong)
        return None

    @functools.cached_property
    def batch_alone_right(self) -> bool:
        """A small batch with one schedule point per row is answered wrong (or raises), while
        each of its rows, asked alone with its schedule numbers as Python floats, is right."""
        case = self.grader.small_batch()
        if self.grader.right(self.learner, case):
            return False
        rows = case.args[0].shape[0]
        return all(self.grader.right(self.learner, case.alone(i)) for i in range(rows))

    @functools.cached_property
    def repeat_differs(self) -> bool:
        first = self.grader.responses(self.learner, self.grader.mid)
        again = self.grader.responses(self.learner, self.grader.mid)
        return first is not None and again is not None and not all(
            a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(first, again, strict=True))

    @functools.cached_property
    def at_zero(self) -> float | None:
        return self.scalar(0.0, 0.0)

    @functools.cached_property
    def proportion(self) -> tuple[float, float] | None:
        """The output for x0 = 1 and for x0 = 10000 (the other input 0), if both came back."""
        signal = self.grader.params.index("x0")
        one, big = ((self.scalar(*((v, 0.0) if signal == 0 else (0.0, v)))) for v in (1.0, 1e4))
        return (one, big) if one is not None and big is not None else None

    @functools.cached_property
    def mid_responses(self) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """(the learner's two unit responses, the reference's) at the grader's first point."""
        g = self.grader
        got = g.responses(self.learner, g.mid)
        if got is None:
            return None
        return got, g.expected(g.mid)

    @functools.cached_property
    def low_precision(self) -> str:
        """"float16" or "bfloat16" when the answers at the first point are within that
        format's rounding of the right ones, are numbers of that format, and are wrong."""
        seen = self.mid_responses
        if seen is None or self.grader.right(self.learner, self.grader.unit(self.grader.mid)):
            return ""
        got, want = seen
        for name, dtype, digits in (("float16", torch.float16, 2.0 ** -10),
                                    ("bfloat16", torch.bfloat16, 2.0 ** -7)):
            def exact(v: float, dtype: torch.dtype = dtype) -> bool:
                return float(torch.tensor(v, dtype=torch.float64).to(dtype)) == v
            if all(exact(v) for v in got) and not all(exact(v) for v in want) \
                    and all(nearly(g, w, 2 * digits) for g, w in zip(got, want, strict=True)):
                return name
        return ""

    @functools.cached_property
    def dtype_changed(self) -> str:
        """The dtype returned for float64 inputs when it is another one while the values are
        right up to float32 rounding ("" otherwise)."""
        case = self.grader.unit(self.grader.mid)
        try:
            out = call(self.learner, case)
        except LearnerProblem:
            return ""
        if not isinstance(out, torch.Tensor) or out.dtype == torch.float64 \
                or out.shape != case.args[0].shape:
            return ""
        err = (out.detach().double() - self.grader.reference(case)).abs()
        return dtype_name(out.dtype) if bool((err <= self.grader.tolerance(case)).all()) else ""

    @functools.cached_property
    def wrong_points(self) -> list[Any] | None:
        """The points of the grader's sweep where the unit probe is answered wrong (None when
        every answer is wrong: then no range is to blame)."""
        g = self.grader
        wrong = [p for p in g.sweep() if not g.right(self.learner, g.unit(p))]
        return wrong if len(wrong) < len(g.sweep()) else None


def only_in(region: Callable[[Any], bool], where: str, why: str) -> Misconception:
    """A row for answers wrong at some points of the sweep, every one of them in `region`
    (described as `where`), and right at every point outside it: the region is where the
    mistake is, and `why` says what to look for there."""
    def fits(seen: Observed) -> bool:
        wrong = seen.wrong_points
        return bool(wrong) and all(region(p) for p in wrong)

    def message(seen: Observed) -> str:
        g, wrong = seen.grader, seen.wrong_points
        line = g.line_at(seen.learner, wrong[0])
        return (f"it is right at the other {g.sweep_word} asked but wrong at {where} "
                f"({g.points_text(wrong)}).{' ' + line if line else ''} {why}")

    return Misconception(fits, message)


def _forms_message(s: Observed) -> str:
    g, (good, bad) = s.grader, s.forms
    how = {"float": "Python floats", "tensor": "0-d tensors"}
    big = all(g.right(s.learner, g.unit(p, bad)) for p in g.points)   # small inputs are right
    try:
        call(s.learner, s.big(bad) if big else g.unit(g.mid, bad))
        verb = "answers wrong"
    except LearnerProblem:
        verb = "raises an error"
    where = (f"on a batch of {BIG_ROWS} points at {g.where_text(g.big_point())} (on small "
             "inputs both are right)" if big else f"at {g.where_text(g.mid)} and every other "
             "point asked")
    size = " or on the input's size" if big else ""
    return (f"it answers right with {g.schedule} given as {how[good]} but {verb} with the "
            f"same values given as {how[bad]}, {where}. A caller may pass either: one formula must "
            f"serve every form; look for a branch on the type of {g.schedule} (isinstance, "
            f"torch.is_tensor){size}.")


def _size_message(s: Observed) -> str:
    g, (asked, rows) = s.grader, s.size_dependent
    return (f"it is right on small inputs and wrong on a batch the size the chapter uses "
            f"({BIG_ROWS} points at {g.where_text(g.big_point())}): {rows} of its {BIG_ROWS} "
            f"rows are wrong in the batch, and each of the first {asked} of them is right when "
            "asked alone. The formula must not depend on how many elements there are: look for "
            "a branch on numel(), len() or the shape.")


def _in_place(s: Observed) -> str:
    return (f"it modifies its inputs in place; the values may be right, but "
            f"{s.grader.overwritten} are overwritten.")


def _offset(s: Observed) -> str:
    (p, q), g = s.grader.spoken, s.grader
    return (f"{g.function}({g.params[0]} = 0, {g.params[1]} = 0) returns {num(s.at_zero)}, not "
            f"0 (at {g.where_text(g.mid)}): something is added that comes from neither {p} nor "
            f"{q}.")


def _not_finite(s: Observed) -> str:
    g = s.grader
    return (f"it returns {num(s.at_zero)} for finite inputs ({g.params[0]} = 0, "
            f"{g.params[1]} = 0 at {g.where_text(g.mid)}): look for a division by zero, a "
            "square root of a negative number or a logarithm of zero.")


def _clipped(s: Observed) -> str:
    one, big = s.proportion
    return (f"large values do not come back in proportion (at {s.grader.where_text(s.grader.mid)},"
            f" x0 = 1 gives {num(one)} but x0 = 10000 gives {num(big)}): "
            f"{s.grader.no_clipping}")


def _is_clipped(s: Observed) -> bool:
    seen = s.proportion
    return seen is not None and not nearly(seen[1], 1e4 * seen[0], CLIPPED)


def _low_precision(s: Observed) -> str:
    (got, want), g = s.mid_responses, s.grader
    return (f"it computes at {s.low_precision} precision somewhere, about "
            f"{3 if s.low_precision == 'float16' else 2} significant digits: at "
            f"{g.where_text(g.mid)} the two {g.weights} it applies, {num(got[0])} and "
            f"{num(got[1])}, "
            f"are {s.low_precision} numbers, close to but not {num(want[0])} and "
            f"{num(want[1])}. Compute in the inputs' dtype (no .half(), .bfloat16() or "
            "autocast).")


def _dtype(s: Observed) -> str:
    g = s.grader
    return (f"it returns {s.dtype_changed} for float64 inputs, with values right up to "
            f"{s.dtype_changed} rounding (at {g.where_text(g.mid)}): keep the inputs' dtype; "
            f"look for .float(), torch.{s.dtype_changed} or a tensor made without "
            "dtype=the input's dtype.")


# The rows both graders start with, in order: what is seen of the function as a whole.
SHARED_FIRST = (
    Misconception(lambda s: "leaves_inputs_unchanged" in s.failed and s.in_place, _in_place),
    Misconception(lambda s: s.forms is not None, _forms_message),
    Misconception(lambda s: s.batch_alone_right, lambda s: s.grader.batch_note),
    # the contract's own message says it all (a shape, a dtype, not a tensor)
    Misconception(lambda s: "returns_tensor" in s.failed
                  and not {"agrees_with_reference", "linear"} & s.failed, ""),
    Misconception(lambda s: s.repeat_differs,
                  lambda s: f"{s.grader.function} gives different results for the same inputs: "
                            f"{s.grader.no_randomness}"),
    Misconception(lambda s: s.at_zero is not None and not math.isfinite(s.at_zero), _not_finite),
    Misconception(lambda s: s.at_zero is not None and s.at_zero != 0.0, _offset),
    Misconception(_is_clipped, _clipped),
    Misconception(lambda s: bool(s.low_precision), _low_precision),
    Misconception(lambda s: s.point is NO_ANSWER, ""),
)

# The rows both graders end with: once the weights at the grader's points are right.
SHARED_LAST = (
    Misconception(lambda s: s.point is not None, ""),   # wrong there, and no row says why
    Misconception(lambda s: bool(s.dtype_changed), _dtype),
    Misconception(lambda s: s.size_dependent is not None, _size_message),
)


def diagnosis(grader: PairGrader, learner: RemoteFunction, failed: set[str],
              table: Sequence[Misconception], point: Callable[[Observed], Any]) -> list[str]:
    """What a grader's `table` names for the learner's function (at most one message), given
    the checks that `failed` and the grader's view of its weights at one point (`point`)."""
    found = first_misconception(table, Observed(grader, learner, failed, point))
    return [found] if found else []
