"""Running a learner's code as untrusted input, in this process.

Everything a learner file can do wrong becomes a `LearnerProblem` with a message in the
learner's terms, never a grader crash: a syntax error, an exception while loading or when
called, `sys.exit`, a missing function or the wrong signature, output by the megabyte (kept to
a bounded buffer), and a call that does not return. The time limit is a SIGALRM interval timer:
the handler raises `LearnerTimeout` inside the learner's Python code, and keeps firing every
50 ms in case the code swallows it; code that swallows it for longer than a grace period ends
the process with a message (batch grading runs each submission in its own process anyway).
Native code (a huge torch kernel) is only interrupted when it returns to Python.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import os
import signal
import sys
import threading
import time
import traceback
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

OUTPUT_LIMIT = 2000        # characters of learner output kept (the rest is only counted)
REFIRE_S = 0.05            # the alarm re-fires this often until the learner code lets go
GRACE_S = 3.0              # ... and after up to this long the process ends with a message


class LearnerProblem(Exception):
    """Learner code could not do what was asked; `str()` is a learner-facing message."""


class NotAttempted(LearnerProblem):
    """The learner code raises NotImplementedError: the stub is still the stub."""


class LearnerTimeout(BaseException):
    """A learner call ran past its time limit. A BaseException, so that neither Hypothesis
    (no shrinking: every shrink step would wait out the limit again) nor a learner's
    `except Exception` catches it."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class BoundedText(io.TextIOBase):
    """A text stream that keeps the first `limit` characters and counts the rest."""

    def __init__(self, limit: int = OUTPUT_LIMIT):
        super().__init__()
        self.limit = limit
        self._kept: list[str] = []
        self._size = 0
        self.total = 0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        text = str(text)
        self.total += len(text)
        room = self.limit - self._size
        if room > 0:
            self._kept.append(text[:room])
            self._size += min(room, len(text))
        return len(text)

    def text(self) -> str:
        return "".join(self._kept)

    def summary(self, label: str) -> str:
        """What the learner's code printed, bounded ("" when it printed nothing)."""
        if not self.total:
            return ""
        shown = self.text().rstrip()
        if self.total <= self.limit:
            return f"{label} printed:\n{shown}"
        return (f"{label} printed {self.total:,} characters; the first {self.limit:,}:\n{shown}"
                f"\n… [{self.total - self.limit:,} more characters not shown]")


@contextlib.contextmanager
def captured(stream: BoundedText) -> Iterator[None]:
    old = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = stream
    try:
        yield
    finally:
        sys.stdout, sys.stderr = old


def _alarm_available() -> bool:
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def time_limit(seconds: float | None, what: str) -> Iterator[None]:
    """Raise LearnerTimeout inside the block once it has run for `seconds`."""
    if not seconds or not _alarm_available():
        yield
        return
    state = {"armed": True, "first": None}
    grace = min(GRACE_S, max(0.5, seconds))

    def on_alarm(signum: int, frame: Any) -> None:
        if not state["armed"]:
            return
        now = time.monotonic()
        if state["first"] is None:
            state["first"] = now
        elif now - state["first"] > grace:
            os.write(2, (f"\n{what} did not return within {seconds:g} s and ignored the "
                         f"interruption for {grace:g} s more; grading stopped.\n").encode())
            os._exit(1)
        raise LearnerTimeout(f"{what} did not return within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    old_timer = signal.setitimer(signal.ITIMER_REAL, seconds, REFIRE_S)
    try:
        yield
    finally:
        state["armed"] = False
        signal.setitimer(signal.ITIMER_REAL, *old_timer)
        signal.signal(signal.SIGALRM, previous)


def where_in_learner_file(err: BaseException, path: Path) -> str:
    """ "line 12, in forward_noise: <the line>" for the deepest frame in the learner's file."""
    frames = [f for f in traceback.extract_tb(err.__traceback__)
              if Path(f.filename) == path or f.filename == str(path)]
    if not frames:
        return ""
    frame = frames[-1]
    code = f": {frame.line.strip()}" if frame.line else ""
    return f"line {frame.lineno}, in {frame.name}{code}"


def describe_exception(err: BaseException, path: Path) -> str:
    text = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
    where = where_in_learner_file(err, path)
    return f"{text} ({where})" if where else text


class LearnerFunction:
    """A learner's function, called under a time limit with its output captured.

    Every call also restores the torch global state the grader depends on (default dtype,
    grad mode), and accumulates the time spent, so the caller can enforce a budget for a
    whole exercise."""

    def __init__(self, fn: Callable, name: str, path: Path, output: BoundedText,
                 call_limit: float | None, budget: float | None):
        self.fn, self.name, self.path, self.output = fn, name, path, output
        self.call_limit, self.budget = call_limit, budget
        self.calls, self.seconds = 0, 0.0

    def __call__(self, *args: Any, describe: Callable[[], str] | None = None) -> Any:
        if self.budget is not None and self.seconds > self.budget:
            raise LearnerTimeout(f"{self.name} used up the {self.budget:g} s allowed for all "
                                 f"its calls ({self.calls} calls so far): it is too slow")
        import torch
        dtype, grad = torch.get_default_dtype(), torch.is_grad_enabled()
        what = f"{self.name}({describe()})" if describe else self.name
        start = time.perf_counter()
        try:
            with captured(self.output), time_limit(self.call_limit, what):
                return self.fn(*args)
        except (LearnerTimeout, KeyboardInterrupt):
            raise
        except NotImplementedError as err:
            raise NotAttempted(f"{self.name} raises NotImplementedError"
                               + (f" ({err})" if str(err) else "")) from None
        except SystemExit as err:
            raise LearnerProblem(f"{self.name} called sys.exit({err.code!r}); a graded "
                                 "function must return a value") from None
        except BaseException as err:  # anything the learner code raises is its own failure
            raise LearnerProblem(f"{self.name} raised {describe_exception(err, self.path)}"
                                 ) from None
        finally:
            self.calls += 1
            self.seconds += time.perf_counter() - start
            torch.set_default_dtype(dtype)
            torch.set_grad_enabled(grad)


def _syntax_message(err: SyntaxError) -> str:
    lines = [f"line {err.lineno}: {err.msg} (SyntaxError)"]
    if err.text:
        lines.append("    " + err.text.rstrip("\n"))
        if err.offset:
            lines.append("    " + " " * (max(err.offset, 1) - 1) + "^")
    return "\n".join(lines)


def load_function(path: Path, name: str, params: tuple[str, ...], *,
                  call_limit: float | None, budget: float | None,
                  output: BoundedText | None = None) -> LearnerFunction:
    """Run the learner's file in a fresh module and return its function `name`.

    Raises LearnerProblem (syntax error, exception or sys.exit while loading, no such
    function, a signature that cannot take `params`) or LearnerTimeout (loading hangs)."""
    path = Path(path)
    output = output if output is not None else BoundedText()
    try:
        source = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise LearnerProblem(f"cannot read {path}: {err}") from None
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as err:
        raise LearnerProblem(f"your file does not parse: {_syntax_message(err)}") from None
    except ValueError as err:  # e.g. a NUL byte in the source
        raise LearnerProblem(f"your file cannot be compiled: {err}") from None
    module = types.ModuleType(f"_learner_{path.stem}")
    module.__file__ = str(path)
    sys.modules[module.__name__] = module  # dataclasses and the like look their module up
    try:
        with captured(output), time_limit(call_limit, f"loading {path.name}"):
            exec(code, module.__dict__)
    except (LearnerTimeout, KeyboardInterrupt):
        raise
    except SystemExit as err:
        raise LearnerProblem(f"your file called sys.exit({err.code!r}) while loading; "
                             "remove it (the graders import your file)") from None
    except BaseException as err:  # the learner's module-level code failed
        raise LearnerProblem(f"your file raised {describe_exception(err, path)} while loading"
                             ) from None
    finally:
        sys.modules.pop(module.__name__, None)
    fn = module.__dict__.get(name)
    wanted = f"{name}({', '.join(params)})"
    if fn is None:
        raise LearnerProblem(f"your file defines no function {name}; the exercise asks for "
                             f"def {wanted}")
    if not callable(fn):
        raise LearnerProblem(f"{name} in your file is not a function (it is of type "
                             f"{type(fn).__name__}); "
                             f"the exercise asks for def {wanted}")
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        signature = None
    if signature is not None:
        try:
            signature.bind(*params)
        except TypeError:
            raise LearnerProblem(f"{name}{signature} cannot be called as {wanted}; keep the "
                                 "exercise's parameters") from None
    return LearnerFunction(fn, name, path, output, call_limit, budget)
