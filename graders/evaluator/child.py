"""The evaluator child: the only process that imports a learner's file.

Run as `python -I child.py` by `graders.evaluator` (in a sandbox when one can be had), it
speaks the frames of `wire.py` on its stdin and stdout and nothing else:

    parent -> child   {"op": "load", "slot", "path", "display", "function", "params"}
                      {"op": "call", "slot", "args": [...]}  + the tensors' float64 bytes
                      {"op": "bye"}
    child -> parent   {"op": "ready"} once torch is imported, then one reply per request

It computes nothing about grades. It turns the learner's answers into numbers and shapes, and
the trusted parent decides what they are worth; whatever this process says (the learner's code
runs in it and could rewrite it) is only ever taken as the learner's answer. Stdlib and torch
only: the graders are not importable here.
"""

from __future__ import annotations

import gc
import inspect
import io
import os
import sys
import traceback
import types
from time import process_time  # bound here: a learner's `time.process_time = ...` misses it

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import wire  # noqa: E402  (beside this file; -I keeps the script's folder off sys.path)

OUTPUT_LIMIT = 2000      # characters of the learner's printed output kept
REPR_LIMIT = 120
SEND_LIMIT = 100_000     # elements of a returned tensor sent back (graded ones have a few)


class Captured(io.TextIOBase):
    """sys.stdout and sys.stderr while learner code runs: the first characters, and a count."""

    def __init__(self) -> None:
        super().__init__()
        self.kept: list[str] = []
        self.size = 0
        self.total = 0
        self.sent = 0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        text = str(text)
        self.total += len(text)
        room = OUTPUT_LIMIT - self.size
        if room > 0:
            self.kept.append(text[:room])
            self.size += min(room, len(text))
        return len(text)

    def news(self) -> str:
        """What was kept since the last call."""
        text = "".join(self.kept)
        new, self.sent = text[self.sent:], len(text)
        return new


def short_repr(value: object) -> str:
    try:
        text = repr(value)
    except BaseException:  # a learner's __repr__ may raise anything
        text = f"<{type(value).__name__} object>"
    return text if len(text) <= REPR_LIMIT else text[:REPR_LIMIT - 3] + "..."


def where(err: BaseException, display: str) -> str:
    """ "line 12, in forward_noise: <the line>" for the deepest frame in the learner's file."""
    frames = [f for f in traceback.extract_tb(err.__traceback__) if f.filename == display]
    if not frames:
        return ""
    frame = frames[-1]
    code = f": {frame.line.strip()}" if frame.line else ""
    return f"line {frame.lineno}, in {frame.name}{code}"


def describe_error(err: BaseException, display: str) -> str:
    try:
        text = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
    except BaseException:
        text = type(err).__name__
    spot = where(err, display)
    return f"{text} ({spot})" if spot else text


class ChildServer:
    """The child's side of the channel: loads the learner's file and answers the trusted
    Evaluator's requests (graders/evaluator/process.py) in plain frames (wire.py)."""
    def __init__(self, inbox: int, outbox: int, torch: types.ModuleType):
        self.inbox, self.outbox, self.torch = inbox, outbox, torch
        self.functions: dict[str, tuple[object, str]] = {}
        self.output = Captured()
        self.pid = os.getpid()

    # ---- plain data in and out ---------------------------------------------------------
    def tensor_in(self, spec: dict, payload: bytes) -> object:
        torch = self.torch
        start, count = int(spec["offset"]), int(spec["count"])
        raw = bytearray(payload[start:start + 8 * count])
        values = torch.frombuffer(raw, dtype=torch.float64) if count else \
            torch.zeros(0, dtype=torch.float64)
        return values.reshape(spec["shape"]).to(getattr(torch, spec["dtype"]))

    def value_out(self, value: object, chunks: list[bytes], offset: list[int]) -> dict:
        torch = self.torch
        if not isinstance(value, torch.Tensor):
            return {"kind": "other", "type": type(value).__name__, "repr": short_repr(value)}
        spec: dict = {"kind": "tensor", "type": type(value).__name__}
        try:
            # A subclass's own __torch_function__ answers for it here as it does for anything
            # else the learner computes: either way the trusted side receives only numbers.
            base = value.as_subclass(torch.Tensor).detach()
            spec.update(layout=str(base.layout).replace("torch.", ""),
                        device=str(base.device), dtype=str(base.dtype).replace("torch.", ""),
                        shape=list(base.shape))
            if base.numel() > SEND_LIMIT:  # described, not sent: the shape says enough
                spec.update(offset=0, count=0, omitted=True)
                return spec
            if base.layout != torch.strided:
                base = base.to_dense()
            if base.is_complex():
                spec["complex"] = True
                base = base.real
            flat = base.cpu().to(torch.float64).contiguous().reshape(-1)
            data = flat.numpy().tobytes()
        except BaseException as err:  # a tensor that cannot be read back is the learner's
            return {"kind": "other", "type": type(value).__name__,
                    "repr": f"unreadable tensor ({describe_error(err, '')})"}
        spec.update(offset=offset[0], count=len(data) // 8)
        chunks.append(data)
        offset[0] += len(data)
        return spec

    def reply(self, header: dict, payload: bytes = b"") -> None:
        header["printed"] = self.output.news()
        header["printed_total"] = self.output.total
        wire.write_frame(self.outbox, header, payload)

    # ---- the requests --------------------------------------------------------------------
    def load(self, req: dict) -> None:
        display = str(req["display"])
        name, params = str(req["function"]), [str(p) for p in req["params"]]
        try:
            with open(req["path"], "rb") as f:
                source = f.read()
        except OSError as err:
            return self.reply({"ok": False, "kind": "unreadable",
                               "problem": f"cannot read {display}: {err.strerror}"})
        try:  # bytes, as Python runs a file: a BOM, a coding line and CRLF all work
            code = compile(source, display, "exec")
        except SyntaxError as err:
            lines = [f"line {err.lineno}: {err.msg} (SyntaxError)"]
            if err.text:
                lines.append("    " + err.text.rstrip("\r\n"))
                if err.offset:
                    lines.append("    " + " " * (max(err.offset, 1) - 1) + "^")
            return self.reply({"ok": False, "kind": "syntax",
                               "problem": "your file does not parse: " + "\n".join(lines)})
        except ValueError as err:  # a NUL byte
            return self.reply({"ok": False, "kind": "syntax",
                               "problem": f"your file cannot be compiled: {err}"})
        module = types.ModuleType(f"_learner_{req['slot']}")
        module.__file__ = display
        sys.modules[module.__name__] = module  # dataclasses and the like look it up
        try:
            self.run_learner(lambda: exec(code, module.__dict__))
        except SystemExit as err:
            return self.reply({"ok": False, "kind": "exit", "problem": f"your file called "
                               f"sys.exit({err.code!r}) while loading; remove it (the graders "
                               "import your file)"})
        except BaseException as err:
            return self.reply({"ok": False, "kind": "raised", "problem":
                               f"your file raised {describe_error(err, display)} while loading"})
        fn = module.__dict__.get(name)
        wanted = f"{name}({', '.join(params)})"
        if fn is None:
            return self.reply({"ok": False, "kind": "missing", "problem": f"your file defines "
                               f"no function {name}; the exercise asks for def {wanted}"})
        if not callable(fn):
            return self.reply({"ok": False, "kind": "missing", "problem":
                               f"{name} in your file is not a function (it is of type "
                               f"{type(fn).__name__}); the exercise asks for def {wanted}"})
        try:
            signature = inspect.signature(fn)
        except (TypeError, ValueError):
            signature = None  # a builtin or an odd callable: its calls will tell
        if signature is not None:
            try:
                signature.bind(*params)
            except TypeError:
                return self.reply({"ok": False, "kind": "signature", "problem":
                                   f"{name}{signature} cannot be called as {wanted}; keep the "
                                   "exercise's parameters"})
        self.functions[str(req["slot"])] = (fn, display)
        self.reply({"ok": True})

    def run_learner(self, thunk: object) -> object:
        torch = self.torch
        dtype, grad = torch.get_default_dtype(), torch.is_grad_enabled()
        old = sys.stdout, sys.stderr
        sys.stdout = sys.stderr = self.output
        try:
            return thunk()
        finally:
            if os.getpid() != self.pid:
                # a copy the learner's code forked, back from it: only the process the
                # parent started answers requests, so the copy ends here, without a word
                os._exit(0)
            sys.stdout, sys.stderr = old
            torch.set_default_dtype(dtype)
            torch.set_grad_enabled(grad)

    def call(self, req: dict, payload: bytes) -> None:
        fn, display = self.functions[str(req["slot"])]
        args = [self.tensor_in(a, payload) if a["kind"] == "tensor" else float(a["value"])
                for a in req["args"]]
        chunks: list[bytes] = []
        offset = [0]
        cpu = process_time()
        try:
            out = self.run_learner(lambda: fn(*args))
        except NotImplementedError as err:
            status, text = "not_implemented", str(err)
        except SystemExit as err:
            status, text = "exit", repr(err.code)
        except BaseException as err:
            status, text = "raised", describe_error(err, display)
        else:
            status, text = "ok", ""
        # this process's CPU seconds in the call: the per-exercise budget counts them (a
        # loaded machine stretches wall time, not these); self-reported, so the trusted side
        # also keeps a far larger wall-time cap
        header: dict = {"status": status, "error": text, "cpu_s": process_time() - cpu}
        if status == "ok":
            header["out"] = self.value_out(out, chunks, offset)
        header["after"] = [self.value_out(a, chunks, offset)
                           if isinstance(a, self.torch.Tensor) else None for a in args]
        self.reply(header, b"".join(chunks))

    def serve_toy(self, req: dict) -> None:
        """Train and sample the ring toy twice, with the reference's function and with the
        learner's in its place (`target`: q_sample or posterior_mean), or only with the
        learner's when `reference` is false. Not a grade: the trusted side only shows what
        comes back. The samples return as float64 bytes."""
        fn, display = self.functions[str(req["slot"])]
        import reference.diffusion as rd
        torch = self.torch
        args = rd.parse_args([str(a) for a in req["argv"]])
        target = str(req["target"])
        original = getattr(rd, target)
        chunks: list[bytes] = []
        runs: dict = {}
        both = (("reference", original), ("yours", fn))
        for who, impl in both if req.get("reference", True) is not False else both[1:]:
            setattr(rd, target, impl)
            try:
                with torch.random.fork_rng():
                    model, sched, losses = self.run_learner(lambda: rd.train_toy(args))
                    samples = self.run_learner(lambda m=model, k=sched: rd.sample_toy(
                        m, k, rd.N_TOY, args.seed + 1))
                flat = torch.as_tensor(samples).detach().to(torch.float64).reshape(-1)
                runs[who] = {"offset": sum(map(len, chunks)), "count": int(flat.numel()),
                             "loss_first": float(sum(losses[:100]) / 100),
                             "loss_last": float(sum(losses[-100:]) / 100)}
                chunks.append(flat.numpy().tobytes())
            except BaseException as err:  # the learner's function broke the run
                runs[who] = {"error": describe_error(err, display)}
            finally:
                setattr(rd, target, original)
        self.reply({"runs": runs}, b"".join(chunks))

    def serve(self) -> int:
        while True:
            try:
                req, payload = wire.read_frame(self.inbox)
            except wire.WireError:
                return 0  # the parent went away
            op = req.get("op")
            if op == "load":
                self.load(req)
            elif op == "call":
                self.call(req, payload)
            elif op == "run_toy":
                self.serve_toy(req)
            elif op == "bye":
                os._exit(0)  # no interpreter shutdown: ~0.4 s for one that imported torch
            else:
                self.reply({"ok": False, "problem": f"unknown request {op!r}"})


def main() -> int:
    if len(sys.argv) > 1:  # the folder of what learner code may import beyond site-packages
        sys.path.append(sys.argv[1])
    # The frames keep stdin and stdout to themselves; the learner's prints, at the Python
    # level, land in Captured, and at the fd level in stderr (bounded by the parent).
    inbox, outbox = os.dup(0), os.dup(1)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(2, 1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # torch's import makes about 180,000 objects that live as long as the process. The
    # collector would scan them again and again while they are made, and in every full
    # collection after; with it paused during the imports and those objects frozen (left out
    # of every later collection), the child is ready ~0.15 s of CPU sooner. Learner code runs
    # with the collector on, as in any interpreter.
    gc.disable()
    import torch
    torch.set_num_threads(1)
    # A learner who draws random numbers gets the same ones on every run: same verdict.
    import random

    import numpy
    gc.freeze()
    gc.enable()
    random.seed(0)
    numpy.random.seed(0)
    torch.manual_seed(0)
    wire.write_frame(outbox, {"op": "ready", "torch": torch.__version__, "pid": os.getpid()})
    return ChildServer(inbox, outbox, torch).serve()


if __name__ == "__main__":
    sys.exit(main())
