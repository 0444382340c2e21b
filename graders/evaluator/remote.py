"""The learner's function as the trusted side calls it, and what it sends back rebuilt.

A RemoteFunction (made by Evaluator.load, process.py) sends its arguments to the evaluator
child as float64 bytes with their dtype and shape, and rebuilds from the numbers and shapes
that come back (wire.py) tensors of its own, so a learner's type can lie about nothing, and an
in-place change to an argument shows in the numbers sent back. What is no plain dense real CPU
tensor comes back as a Returned: a description, never a learner's object. `toy_runs_with`
asks the child for the ring toy's runs and rebuilds their samples the same way.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, NoReturn, Protocol

from graders.evaluator.errors import (
    LearnerProblem,
    LearnerStopped,
    NotAttempted,
    without_reference,
)
from graders.evaluator.text import quoted_after_first, received

REAL_DTYPES = ("float32", "float64", "float16", "bfloat16", "int8", "int16", "int32",
               "int64", "uint8", "bool")
PRINTED_LIMIT = 4000
MAX_ELEMENTS = 1 << 20
WALL_FACTOR = 10.0   # the wall-time cap on a function's calls, as a multiple of its CPU budget


class Channel(Protocol):
    """What a RemoteFunction asks of the Evaluator that loaded it (process.py)."""
    library: dict

    def request(self, header: dict, payload: bytes, seconds: float, what: str
                ) -> tuple[dict, bytes]: ...

    def _stop(self, message: str, kind: str) -> NoReturn: ...


@dataclasses.dataclass
class Returned:
    """What came back when it was not a plain dense real CPU tensor (never a learner object)."""
    type_name: str
    text: str = ""
    dtype: str = ""
    layout: str = ""
    device: str = ""
    shape: tuple[int, ...] = ()
    is_tensor: bool = False

    def __repr__(self) -> str:
        return self.text or self.type_name


def toy_runs_with(evaluator: Channel, fn: RemoteFunction, target: str, argv: list[str],
                  seconds: float = 300.0, with_reference: bool = True) -> dict[str, Any]:
    """The ring toy trained and sampled with the reference's `target` and with the learner's
    function in its place, in the evaluator child: {"reference"|"yours": {"samples": tensor
    (n, 2), "loss_first", "loss_last"} or {"error": text}} ("yours" alone when not
    `with_reference`: a caller that has the reference's run at these arguments). Raises
    LearnerStopped."""
    import torch
    header, payload = evaluator.request({"op": "run_toy", "slot": fn.slot, "target": target,
                                         "argv": argv, "reference": with_reference}, b"",
                                        seconds, f"the toy run with {fn.name}")
    runs = header.get("runs")
    out: dict[str, Any] = {}
    for who in ("reference", "yours") if with_reference else ("yours",):
        run = runs.get(who) if isinstance(runs, dict) else None
        if not isinstance(run, dict):
            evaluator._stop("the toy run sent back no result", "protocol")
        if "error" in run:
            out[who] = {"error": received(run["error"], 2000)}
            continue
        offset, count = run.get("offset"), run.get("count")
        if not (isinstance(offset, int) and isinstance(count, int) and count % 2 == 0
                and 0 <= offset and offset + 8 * count <= len(payload) and count <= 200_000):
            evaluator._stop("the toy run sent back samples outside its frame", "protocol")
        samples = torch.frombuffer(bytearray(payload[offset:offset + 8 * count]),
                                   dtype=torch.float64).reshape(-1, 2).float()
        out[who] = {"samples": samples, "loss_first": float(run.get("loss_first", "nan")),
                    "loss_last": float(run.get("loss_last", "nan"))}
    return out


class RemoteFunction:
    """The learner's function as the trusted side calls it: real tensors in, rebuilt tensors
    (or a Returned description) out. Counts calls and time for a per-exercise budget: CPU
    seconds, which a busy machine barely changes, so the same file gets the same verdict;
    the child reports them, so a far larger wall-time cap stops one that lies or sleeps."""

    def __init__(self, evaluator: Channel, slot: str, name: str, display: str,
                 call_limit: float, budget: float | None):
        self.evaluator, self.slot, self.name, self.path = evaluator, slot, name, display
        self.call_limit, self.budget = call_limit, budget
        self.calls, self.seconds, self.wall = 0, 0.0, 0.0   # seconds: CPU (the budget's)
        self.printed = ""
        self.printed_total = 0
        # (arguments as sent, what came back) of the first calls, when a caller asks for it:
        # the suite asks them again later to see that answers do not depend on call order
        self.log: list[tuple[tuple, Any]] | None = None
        self.log_limit = 0

    def _printed(self, text: str, total: Any) -> None:
        if len(self.printed) < PRINTED_LIMIT:
            self.printed += text[:PRINTED_LIMIT - len(self.printed)]
        if isinstance(total, int) and total >= self.printed_total:
            self.printed_total = total

    def __call__(self, *args: Any, describe: Callable[[], str] | None = None) -> Any:
        import torch
        if self.budget is not None and self.seconds > self.budget:
            raise LearnerStopped(f"{self.name} used up the {self.budget:g} s of CPU time "
                                 f"allowed for all its calls ({self.calls} calls so far): it is "
                                 "too slow")
        if self.budget is not None and self.wall > WALL_FACTOR * self.budget:
            raise LearnerStopped(f"{self.name}'s calls took over {WALL_FACTOR * self.budget:g} s "
                                 f"of wall time together ({self.calls} calls so far), though "
                                 "they used little CPU: it waits or sleeps")
        specs, chunks, offset = [], [], 0
        for arg in args:
            if isinstance(arg, torch.Tensor):
                data = arg.detach().to(torch.float64).contiguous().reshape(-1).numpy().tobytes()
                specs.append({"kind": "tensor", "dtype": str(arg.dtype).replace("torch.", ""),
                              "shape": list(arg.shape), "offset": offset,
                              "count": len(data) // 8})
                chunks.append(data)
                offset += len(data)
            else:
                specs.append({"kind": "float", "value": float(arg)})
        what = f"{self.name}({describe()})" if describe else self.name
        start = time.perf_counter()
        try:
            header, payload = self.evaluator.request(
                {"op": "call", "slot": self.slot, "args": specs}, b"".join(chunks),
                self.call_limit, what)
        finally:
            self.calls += 1
            self.wall += time.perf_counter() - start
        # the child's CPU seconds in the learner's code (wall time when it sent none usable)
        cpu = header.get("cpu_s") if isinstance(header, dict) else None
        self.seconds += cpu if isinstance(cpu, float) and 0.0 <= cpu < 1e6 else \
            time.perf_counter() - start
        keep = self.log is not None and len(self.log) < self.log_limit
        sent = tuple(a.clone() if isinstance(a, torch.Tensor) else a for a in args) if keep \
            else ()
        try:
            out = self._decode(header, payload, args)
            if keep:
                self.log.append((sent, out))
            return out
        except _Malformed as err:
            self.evaluator._stop(f"the process running your code sent a malformed reply "
                                 f"({err}) for {what}: it broke the grading channel, so none "
                                 "of its answers count",
                                 "protocol")

    def _decode(self, header: dict, payload: bytes, args: tuple) -> Any:
        import torch
        self._printed(received(header.get("printed"), PRINTED_LIMIT), header.get("printed_total"))
        status = header.get("status")
        after = header.get("after")
        if not isinstance(after, list) or len(after) != len(args):
            raise _Malformed("no state of the arguments")
        for k, (arg, spec) in enumerate(zip(args, after, strict=True)):
            if isinstance(arg, torch.Tensor):
                value = _rebuild(spec, payload)
                if isinstance(value, torch.Tensor) and value.shape == arg.shape:
                    if not torch.equal(value.to(arg.dtype), arg):
                        with torch.no_grad():
                            arg.copy_(value.to(arg.dtype))
                elif isinstance(value, torch.Tensor):  # never resized here: the caller's
                    raise LearnerProblem(               # code relies on its shapes
                        f"{self.name} changed the shape of its argument {k + 1} in place, "
                        f"from {tuple(arg.shape)} to {tuple(value.shape)}; a graded function "
                        "must leave its inputs as they are")
        error = quoted_after_first(received(header.get("error"), 2000))
        if status == "ok":
            return _rebuild(header.get("out"), payload)
        if status == "not_implemented":
            raise NotAttempted(f"{self.name} raises NotImplementedError"
                               + (f" ({error})" if error else ""))
        if status == "exit":
            raise LearnerProblem(f"{self.name} called sys.exit({error}); a graded function "
                                 "must return a value")
        if status == "raised":
            raise LearnerProblem(without_reference(f"{self.name} raised {error}", self.name,
                                                    self.evaluator.library))
        raise _Malformed(f"status {status!r}")


class _Malformed(Exception):
    pass


def _rebuild(spec: Any, payload: bytes) -> Any:
    """A trusted tensor from a description and float64 bytes, or a Returned."""
    import torch
    if not isinstance(spec, dict):
        raise _Malformed("a value that is not described")
    kind = spec.get("kind")
    if kind == "other":
        name = received(spec.get("type"), 80) or "object"
        return Returned(name, f"{name} ({received(spec.get('repr'), 120)})")
    if kind != "tensor":
        raise _Malformed(f"a value of kind {kind!r}")
    shape, dtype = spec.get("shape"), spec.get("dtype")
    offset, count = spec.get("offset"), spec.get("count")
    if not (isinstance(shape, list) and all(isinstance(s, int) and 0 <= s <= MAX_ELEMENTS
                                            for s in shape) and len(shape) <= 8):
        raise _Malformed("a tensor shape that is not a list of sizes")
    if not (isinstance(offset, int) and isinstance(count, int) and 0 <= offset
            and 0 <= count <= MAX_ELEMENTS and offset + 8 * count <= len(payload)):
        raise _Malformed("tensor values outside the frame")
    layout, device = received(spec.get("layout"), 40), received(spec.get("device"), 40)
    info = Returned(received(spec.get("type"), 80) or "Tensor", "", received(dtype, 40), layout,
                    device, tuple(shape), True)
    if spec.get("omitted") is True and count == 0:
        info.text = f"a tensor of shape {tuple(shape)} (too large to send back)"
        return info
    if math.prod(shape) != count:
        raise _Malformed("a tensor whose shape does not match its values")
    if dtype not in REAL_DTYPES or layout != "strided" or device != "cpu" or spec.get("complex"):
        info.text = f"a {info.dtype} {layout} tensor on {device}"
        return info
    values = torch.frombuffer(bytearray(payload[offset:offset + 8 * count]),
                              dtype=torch.float64) if count else torch.zeros(0, dtype=torch.float64)
    return values.reshape(shape).to(getattr(torch, dtype))
