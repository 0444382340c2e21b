"""The evaluator child as the trusted side runs it: started, spoken to, limited and ended.

An Evaluator starts `child.py` in a fresh interpreter, in a sandbox (`sandbox.py`) when one can
be had, with the system-call filter (`seccomp.py`) and the limits of Limits, and hands it a
private copy of each file to grade (`copy_regular`: never through a link, never from a FIFO).
It speaks to the child in plain frames (`wire.py`); `load` gives the learner's function as a
RemoteFunction (`remote.py`). A child that does not answer in time, dies or breaks the
protocol is killed, with anything it started, and the Evaluator raises LearnerStopped from
then on (`errors.py`).
"""

from __future__ import annotations

import contextlib
import dataclasses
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
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from graders.evaluator import sandbox as _sandbox
from graders.evaluator import seccomp as _seccomp
from graders.evaluator import wire
from graders.evaluator.errors import LearnerProblem, LearnerStopped, without_reference
from graders.evaluator.remote import PRINTED_LIMIT, RemoteFunction
from graders.evaluator.text import escaped, last_output, quoted_after_first, received

HERE = Path(__file__).resolve().parent
# What a child may import besides the Python environment, when it is given it: the chapter's
# own program, which the toy runs need (`run`, the generator). A child that grades is not
# given it: an answer that imports the reference's function is no answer (an exercise asks
# the learner to write that function), so importing it fails, with NO_REFERENCE (errors.py)
# as the reason.
LIBRARY = {"reference": HERE.parents[1] / "reference"}
FILE_LIMIT = 1_000_000            # bytes of a graded file
STDERR_TAIL = 1500
LEAVE_S = 1.0                     # how long a child asked to leave has before it is killed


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

    def _stop(self, message: str, kind: str) -> NoReturn:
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
                           + last_output(tail), "crashed")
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
                       + last_output(tail), "crashed")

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
        printed = received(header.get("printed"), PRINTED_LIMIT)
        if header.get("ok") is not True:
            problem = quoted_after_first(received(header.get("problem"), 3000)) \
                or "the file could not be loaded"
            raise LearnerProblem(without_reference(problem, display, self.library))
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

