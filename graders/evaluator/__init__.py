"""The one place untrusted code runs: an evaluator child process, spoken to in plain data.

The trusted side (this module, and everything that decides a grade) never imports a learner's
file. It starts `child.py` in a fresh interpreter, in a sandbox (`sandbox.py`) when one can be
had, hands it a private copy of the file, and sends it calls: tensors as float64 bytes with
their dtype and shape. The child sends back what the learner's function returned and what its
tensor arguments hold afterwards, as numbers and shapes only (`wire.py`). From those the trusted
side rebuilds its own tensors, so a learner's type can lie about nothing, and an in-place
change shows in the numbers sent back.

Every way the child can misbehave ends as an exception with a learner-facing message:
LearnerProblem (the function raised, the file does not load), NotAttempted (it raises
NotImplementedError), LearnerStopped (no reply in time, the child died, or it sent a frame
that is malformed or oversized; the child is then killed, with anything it started).
Every text that comes from the child reaches a report through `escaped`: a learner's print or
error message cannot clear a terminal, move its cursor or reorder what an instructor reads.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import resource
import select
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.evaluator import sandbox as _sandbox
from graders.evaluator import seccomp as _seccomp
from graders.evaluator import wire
from graders.results import quote_learner_output

HERE = Path(__file__).resolve().parent
# What a child may import besides the Python environment, when it is given it: the chapter's
# own program, which the toy runs need (`run`, the generator). A child that grades is not
# given it: an answer that imports the reference's function is no answer (an exercise asks
# the learner to write that function), so importing it fails, with NO_REFERENCE as the reason.
LIBRARY = {"reference": HERE.parents[1] / "reference"}
NO_REFERENCE = ("imports the chapter's reference program, which is not there when your code is "
                "graded: a graded function must be your own code, so write the formula out")
FILE_LIMIT = 1_000_000            # bytes of a graded file
STDERR_TAIL = 1500
REAL_DTYPES = ("float32", "float64", "float16", "bfloat16", "int8", "int16", "int32",
               "int64", "uint8", "bool")
PRINTED_LIMIT = 4000
LEAVE_S = 1.0                     # how long a child asked to leave has before it is killed
MAX_ELEMENTS = 1 << 20


@dataclasses.dataclass(frozen=True)
class Limits:
    call_s: float = 2.0              # one call of the learner's function
    load_s: float = 10.0             # loading the learner's file
    start_s: float = 120.0           # the child's start (imports torch; a busy machine is slow)
    memory: int = 6 << 30            # address space of a process (torch alone maps ~3.3
                                     # GB), and as root the memory of the whole sandbox
    cpus: float = 1.0                # as root: the cores the whole sandbox may keep busy
    file_size: int = 64 << 20        # bytes the child may write to one file
    processes: int = 64              # processes (and threads) inside the sandbox
    exercise_s: float | None = None  # wall-clock for one exercise's calls (batch --timeout)
    # (uid, gid) an unsandboxed child drops to before it runs anything: the autograder's
    # fallback where bubblewrap cannot make namespaces (a container run as root)
    run_as: tuple[int, int] | None = None


class LearnerProblem(Exception):
    """The learner's code could not do what was asked; `str()` is a learner-facing message."""


class NotAttempted(LearnerProblem):
    """The learner's code raises NotImplementedError: the stub is still the stub."""


class LearnerStopped(BaseException):
    """No more calls can be made: a call ran past its limit, the child died, or it broke the
    protocol (`kind`: "timeout", "crashed" or "protocol"). A BaseException, so that neither
    Hypothesis (no shrinking: every shrink step would wait out the limit again) nor a
    property's own `except Exception` swallows it."""

    def __init__(self, message: str, kind: str = "timeout"):
        super().__init__(message)
        self.message = message
        self.kind = kind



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


def copy_regular(src: Path, dest: Path, limit: int = FILE_LIMIT) -> str:
    """Copy a regular file without following a symlink or blocking on a FIFO: '' or why not."""
    try:
        fd = os.open(src, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as err:
        return "is a symbolic link; submit the file itself" if err.errno == 40 \
            else f"cannot be read ({err.strerror})"
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):  # a folder or a device opens too, and fdopen then fails
        os.close(fd)
        return "is not a regular file"
    with os.fdopen(fd, "rb") as f:
        if info.st_size > limit:
            return f"is {info.st_size:,} bytes (more than the {limit:,} allowed)"
        data = f.read(limit + 1)
    dest.write_bytes(data)
    os.chmod(dest, 0o644)
    return ""


def _limit_child(limits: Limits, sandboxed: bool, cap: _sandbox.Cgroups | None,
                 filter_bytes: bytes | None) -> Callable[[], None]:
    """What the forked child does before it executes the sandbox (or, unsandboxed, the
    interpreter): join the cgroups while it may, take its rlimits, and, in the fallback
    without namespaces, drop to its uid and load the system-call filter itself."""
    def apply() -> None:  # runs in the forked child, before exec
        if cap is not None:
            cap.enter()
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        resource.setrlimit(resource.RLIMIT_FSIZE, (limits.file_size, limits.file_size))
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_AS, (limits.memory, limits.memory))
        if cap is None or "pids" not in cap.limited:
            # counted over all processes of the uid: a pids cgroup, where there is one,
            # bounds each sandbox on its own instead
            with contextlib.suppress(ValueError, OSError):
                resource.setrlimit(resource.RLIMIT_NPROC, (limits.processes, limits.processes))
        if not sandboxed and limits.run_as is not None:
            # A uid of its own: groups, then gid, then uid, so that nothing of root's is kept
            # (a failure here stops the exec); then the filter, which needs no_new_privs.
            uid, gid = limits.run_as
            os.setgroups([])
            os.setresgid(gid, gid, gid)
            os.setresuid(uid, uid, uid)
            if filter_bytes is not None:
                _seccomp.install(filter_bytes)
    return apply


class Evaluator:
    """One child process grading the files given to it (name -> path on the host).

        with Evaluator({"ex3.py": path}) as ev:
            fn = ev.load("ex3.py", "forward_noise", ("x0", "noise", "acp"), display="ex3.py")
            out = fn(x0, noise, 0.5)
    """

    def __init__(self, files: dict[str, Path] | None = None, *, sandbox: bool | None = None,
                 limits: Limits | None = None, reference: bool = False):
        """`reference`: give the child the chapter's reference package (the toy runs need
        it; grading must not, see LIBRARY)."""
        self.limits = limits or Limits()
        self.library = LIBRARY if reference else {}
        self.problems: dict[str, str] = {}
        self.files: dict[str, Path] = {}
        self._tmp = Path(tempfile.mkdtemp(prefix="z2r-eval-"))
        self.scratch = self._tmp / "scratch"
        self.scratch.mkdir()
        os.chmod(self._tmp, 0o711)
        os.chmod(self.scratch, 0o755)
        for name, src in (files or {}).items():
            self.add(name, src)
        if sandbox is None:
            sandbox = not _sandbox.unavailable()
        self.sandboxed = bool(sandbox)
        self.proc: subprocess.Popen | None = None
        self._cap: _sandbox.Cgroups | None = None
        self.ready = False
        self.isolation = ""
        self.dead: LearnerStopped | None = None
        self.closed = False
        self.deadline: float | None = None   # time.monotonic() past which nothing is waited for
        self._slots = 0
        self.start()

    def add(self, name: str, src: Path) -> None:
        """Give the child a private copy of `src` as `name` (possible after the start: the
        child sees its scratch folder as it is when it loads a file)."""
        self.files[name] = Path(src)
        problem = copy_regular(Path(src), self.scratch / name)
        if problem:
            self.problems[name] = problem

    # ---- the process --------------------------------------------------------------------
    def start(self) -> None:
        filter_bytes = _seccomp.program()
        filter_fd = _seccomp.pipe_with(filter_bytes) if self.sandboxed and filter_bytes \
            else None
        if self.sandboxed:
            argv = _sandbox.command([sys.executable, "-I", f"{_sandbox.EVALUATOR}/child.py",
                                     _sandbox.LIBRARY], self.scratch, HERE, self.library,
                                    filter_fd)
            cwd = "/"
            self.where = _sandbox.SCRATCH
        else:
            library = self._tmp / "lib"  # the chapter's reference package, and nothing else
            library.mkdir()
            for name, path in self.library.items():
                (library / name).symlink_to(path)
            argv = [sys.executable, "-I", str(HERE / "child.py"), str(library)]
            cwd = str(self.scratch)
            self.where = str(self.scratch)
        # root-owned and not the child's: it may write to it, never chmod or chown it
        self._stderr = open(self._tmp / "stderr.txt", "w+b")  # noqa: SIM115
        env = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "OMP_NUM_THREADS": "1",
               "HOME": str(self.scratch), "PYTHONDONTWRITEBYTECODE": "1"}
        confined = self.sandboxed or self.limits.run_as is not None
        self._cap = _sandbox.Cgroups(self.limits.processes, self.limits.memory,
                                     self.limits.cpus) if confined else None
        filtered = filter_bytes is not None and confined
        self.isolation = _sandbox.held(
            sandboxed=self.sandboxed, filtered=filtered, cap=self._cap,
            uid=self.limits.run_as[0] if self.limits.run_as else None)
        try:
            self.proc = subprocess.Popen(
                argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                cwd=cwd, env=env, start_new_session=True,
                pass_fds=() if filter_fd is None else (filter_fd,),
                preexec_fn=_limit_child(self.limits, self.sandboxed, self._cap,
                                        filter_bytes if filtered else None))
        finally:
            if filter_fd is not None:
                os.close(filter_fd)
        self._in = self.proc.stdout.fileno()
        self._out = self.proc.stdin.fileno()
        os.set_blocking(self._out, False)  # a child that stops reading cannot stall us

    def _wait_ready(self) -> None:
        if self.ready:
            return
        header, _ = self._receive(self.limits.start_s, "starting the evaluator")
        if header.get("op") != "ready":
            self._stop("the evaluator sent something else than its ready signal", "protocol")
        self.ready = True

    def stderr_tail(self) -> str:
        try:
            self._stderr.flush()
            size = os.fstat(self._stderr.fileno()).st_size
            self._stderr.seek(max(0, size - STDERR_TAIL))
            return escaped(self._stderr.read().decode("utf-8", "replace").strip()
                           )[-STDERR_TAIL:]
        except (OSError, ValueError):
            return ""

    def _exit_text(self) -> str:
        code = self.proc.poll() if self.proc else None
        if code is None:
            return "stopped answering"
        if self.sandboxed and code > 128:  # bwrap reports a signal as 128 + its number
            code = 128 - code
        if code < 0:
            with contextlib.suppress(ValueError):
                return f"was killed by signal {-code} ({signal.Signals(-code).name})"
            return f"was killed by signal {-code}"
        return f"ended with exit code {code}"

    def _stop(self, message: str, kind: str) -> None:
        self.kill()
        self.dead = LearnerStopped(message, kind)
        raise self.dead

    def start_exercise(self) -> None:
        """From now on, the exercise's wall-clock limit (Limits.exercise_s) runs."""
        if self.limits.exercise_s is not None:
            self.deadline = time.monotonic() + self.limits.exercise_s

    def _receive(self, seconds: float, what: str) -> tuple[dict, bytes]:
        if self.dead:
            raise self.dead
        until = time.monotonic() + seconds
        overall = self.deadline is not None and self.deadline < until
        try:
            return wire.read_frame(self._in, self.deadline if overall else until)
        except wire.WireTimeout:
            if overall:
                self._stop(f"grading did not finish within {self.limits.exercise_s:g} s "
                           f"(during {what}); it was stopped", "timeout")
            self._stop(f"{what} did not return within {seconds:g} s; it was stopped",
                       "timeout")
        except wire.WireError as err:
            with contextlib.suppress(subprocess.TimeoutExpired):
                wait_for_exit(self.proc, 1.0)
            if "closed" in str(err):
                tail = self.stderr_tail()
                self._stop(f"the process running your code {self._exit_text()} during "
                           f"{what}: it may call os._exit or crash the interpreter"
                           + _last_output(tail), "crashed")
            self._stop(f"the process running your code sent {err} during {what}: it broke "
                       "the grading channel, so none of its answers count", "protocol")
        raise AssertionError("unreachable")

    def _send(self, header: dict, payload: bytes = b"") -> None:
        if self.dead:
            raise self.dead
        try:
            wire.write_frame(self._out, header, payload, time.monotonic() + self.limits.call_s)
        except wire.WireTimeout:
            self._stop("the process running your code stopped reading its requests; it was "
                       "stopped", "protocol")
        except OSError:
            tail = self.stderr_tail()
            self._stop(f"the process running your code {self._exit_text()}: it may call "
                       "os._exit or crash the interpreter"
                       + _last_output(tail), "crashed")

    def request(self, header: dict, payload: bytes, seconds: float, what: str
                ) -> tuple[dict, bytes]:
        self._wait_ready()
        self._send(header, payload)
        return self._receive(seconds, what)

    def _leave(self) -> None:
        """Ask a live child to leave and give it LEAVE_S to do so. It ends at once (os._exit:
        nothing to save), and a process that ends is reaped, up through the sandbox's own
        processes: its CPU time then counts in this process's children's time, as a learner's
        check costs it (the promotion gate's time budget reads that). A child that does not
        leave is killed, as every child is."""
        if self.proc is None or self.dead or not self.ready or self.proc.poll() is not None:
            return
        try:
            wire.write_frame(self._out, {"op": "bye"}, b"", time.monotonic() + LEAVE_S)
            wait_for_exit(self.proc, LEAVE_S)
        except (wire.WireError, OSError, subprocess.TimeoutExpired):
            pass

    def kill(self) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired, OSError):
            wait_for_exit(self.proc, 10)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._leave()
        self.kill()  # the group and the sandbox: nothing it started outlives it
        for stream in (self.proc.stdin, self.proc.stdout) if self.proc else ():
            with contextlib.suppress(OSError):
                stream.close()
        with contextlib.suppress(OSError):
            self._stderr.close()
        if self._cap is not None:
            self._cap.remove()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ---- loading ------------------------------------------------------------------------
    def load(self, name: str, function: str, params: tuple[str, ...], *, display: str,
             call_limit: float | None = None, budget: float | None = None) -> RemoteFunction:
        """The learner's `function` from file `name`; raises LearnerProblem or
        LearnerStopped."""
        if name in self.problems:
            raise LearnerProblem(f"{display} {self.problems[name]}")
        self._slots += 1
        slot = f"{self._slots}"
        header, _ = self.request({"op": "load", "slot": slot, "path": f"{self.where}/{name}",
                                  "display": display, "function": function,
                                  "params": list(params)}, b"", self.limits.load_s,
                                 f"loading {display}")
        printed = _text(header.get("printed"), PRINTED_LIMIT)
        if header.get("ok") is not True:
            problem = _quoted_after_first(_text(header.get("problem"), 3000)) \
                or "the file could not be loaded"
            raise LearnerProblem(_without_reference(problem, display, self.library))
        fn = RemoteFunction(self, slot, function, display,
                            call_limit if call_limit is not None else self.limits.call_s, budget)
        fn._printed(printed, header.get("printed_total"))
        return fn


def wait_for_exit(proc: subprocess.Popen, timeout: float) -> None:
    """proc.wait(timeout) without Popen's polling (its sleeps cost each grading ~60 ms): a
    pidfd becomes readable when the process ends (Linux 5.3+; elsewhere Popen's own wait).
    Raises subprocess.TimeoutExpired."""
    if proc.poll() is not None:
        return
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):   # no pidfd here, or the process is already gone
        proc.wait(timeout=timeout)
        return
    try:
        if not select.select([fd], [], [], timeout)[0]:
            raise subprocess.TimeoutExpired(proc.args, timeout)
    finally:
        os.close(fd)
    proc.wait(timeout=timeout)   # it has ended: this reaps it at once


def toy_runs_with(evaluator: Evaluator, fn: RemoteFunction, target: str, argv: list[str],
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
            out[who] = {"error": _text(run["error"], 2000)}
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


def _without_reference(problem: str, who: str, library: dict) -> str:
    """`problem`, or NO_REFERENCE when it is a missing reference package in a grading child."""
    if "reference" not in library and "No module named 'reference" in problem:
        return f"{who} {NO_REFERENCE} ({problem})"
    return problem


def _last_output(tail: str) -> str:
    return f"\nLast output:\n{quote_learner_output(tail)}" if tail else ""


def _quoted_after_first(text: str) -> str:
    """A message that holds the learner's words (an exception's text): its first line goes on
    the report's own line after what it describes; any further line is quoted as learner
    output, so none of them can pass for a line of the report."""
    first, _, rest = text.partition("\n")
    return f"{first}\n{quote_learner_output(rest)}" if rest else first


def _text(value: Any, limit: int) -> str:
    return escaped(value[:limit])[:limit] if isinstance(value, str) else ""  # still bounded


def escaped(text: str) -> str:
    """`text` with each control, format or line-separator character other than a newline or
    a tab written out as its escape (ESC as \\x1b, a right-to-left override as \\u202e; a
    CRLF line end is a newline)."""
    if text.isprintable():
        return text
    return "".join(ch if ch in "\n\t" or not _hidden(ch) else
                   f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else
                   f"\\u{ord(ch):04x}" if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}"
                   for ch in text.replace("\r\n", "\n"))


def _hidden(ch: str) -> bool:
    category = unicodedata.category(ch)
    return category[0] == "C" or category in ("Zl", "Zp")


WALL_FACTOR = 10.0   # the wall-time cap on a function's calls, as a multiple of its CPU budget


class RemoteFunction:
    """The learner's function as the trusted side calls it: real tensors in, rebuilt tensors
    (or a Returned description) out. Counts calls and time for a per-exercise budget: CPU
    seconds, which a busy machine barely changes, so the same file gets the same verdict;
    the child reports them, so a far larger wall-time cap stops one that lies or sleeps."""

    def __init__(self, evaluator: Evaluator, slot: str, name: str, display: str,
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
        self._printed(_text(header.get("printed"), PRINTED_LIMIT), header.get("printed_total"))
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
        error = _quoted_after_first(_text(header.get("error"), 2000))
        if status == "ok":
            return _rebuild(header.get("out"), payload)
        if status == "not_implemented":
            raise NotAttempted(f"{self.name} raises NotImplementedError"
                               + (f" ({error})" if error else ""))
        if status == "exit":
            raise LearnerProblem(f"{self.name} called sys.exit({error}); a graded function "
                                 "must return a value")
        if status == "raised":
            raise LearnerProblem(_without_reference(f"{self.name} raised {error}", self.name,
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
        name = _text(spec.get("type"), 80) or "object"
        return Returned(name, f"{name} ({_text(spec.get('repr'), 120)})")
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
    layout, device = _text(spec.get("layout"), 40), _text(spec.get("device"), 40)
    info = Returned(_text(spec.get("type"), 80) or "Tensor", "", _text(dtype, 40), layout,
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
