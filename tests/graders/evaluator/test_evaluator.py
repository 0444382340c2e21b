"""graders.evaluator: learner code runs in a child; everything it does wrong is a message, and
only numbers come back.

A learner file that leaves the child able to go on is loaded into one shared child (`child`),
as the graders load a submission's files into one; a file that stops it (a hang, a crash, a
cap) gets a child of its own."""

from __future__ import annotations

import itertools
import os
import struct
import textwrap
import time
from pathlib import Path

import pytest
import torch

from graders.evaluator import wire
from graders.evaluator.errors import LearnerProblem, LearnerStopped, NotAttempted
from graders.evaluator.process import Evaluator, Limits
from graders.evaluator.remote import Returned
from tests import ROOT

PARAMS = ("x0", "noise", "acp")


def write(tmp_path: Path, body: str | bytes) -> Path:
    """The learner's file: text (dedented) or exact bytes."""
    path = tmp_path / "learner.py"
    if isinstance(body, str):
        path.write_text(textwrap.dedent(body), encoding="utf-8")
    else:
        path.write_bytes(body)
    return path


def load(tmp_path: Path, body: str | bytes, *, call_limit: float = 1.0,
         budget: float | None = None, limits: Limits | None = None):
    ev = Evaluator({"learner.py": write(tmp_path, body)}, limits=limits)
    try:
        return ev, ev.load("learner.py", "forward_noise", PARAMS, display="learner.py",
                           call_limit=call_limit, budget=budget)
    except BaseException:
        ev.close()
        raise


_names = itertools.count()


@pytest.fixture(scope="module")
def child():
    """One evaluator child for the files that leave it running (each under a name of its own),
    given the reference package as `run`'s children are (the toy runs need it)."""
    with Evaluator(reference=True) as ev:
        yield ev


def load_into(ev: Evaluator, tmp_path: Path, body: str | bytes):
    """forward_noise of `body`, loaded into the running child `ev` as the graders load a file."""
    name = f"case{next(_names)}.py"
    ev.add(name, write(tmp_path, body))
    return ev.load(name, "forward_noise", PARAMS, display="learner.py", call_limit=1.0)


@pytest.mark.child
@pytest.mark.parametrize("body, message", [
    ("def forward_noise(x0, noise, acp):\n    return (x0\n", "line 2"),
    ("import sys\nsys.exit(4)\n", "called sys.exit(4) while loading"),
    ("raise RuntimeError('boom')\n", "raised RuntimeError: boom (line 1"),
    ("def other(x0, noise, acp):\n    return x0\n", "defines no function forward_noise"),
    ("forward_noise = 3\n", "is not a function (it is of type int)"),
    ("def forward_noise(x0):\n    return x0\n",
     "cannot be called as forward_noise(x0, noise, acp)"),
    ("import graders\n", "No module named 'graders'"),   # the graders are not in the child
])
def test_loading_problems_are_learner_problems(child, tmp_path, body, message):
    with pytest.raises(LearnerProblem) as err:
        load_into(child, tmp_path, body)
    assert message in str(err.value)


@pytest.mark.child
def test_a_syntax_error_points_at_the_line_with_a_caret(child, tmp_path):
    with pytest.raises(LearnerProblem) as err:
        load_into(child, tmp_path, "def forward_noise(x0, noise, acp):\n    return x0 +* 2\n")
    text = str(err.value)
    assert "line 2" in text and "return x0 +* 2" in text and "^" in text


@pytest.mark.child
@pytest.mark.parametrize("prefix", [b"\xef\xbb\xbf", b"# -*- coding: latin-1 -*-\r\n", b""])
def test_files_are_read_as_python_reads_them(child, tmp_path, prefix):
    """A BOM, a coding line and CRLF line ends: the file runs as `python file.py` runs it."""
    body = "# caf\xe9\r\ndef forward_noise(x0, noise, acp):\r\n    return x0 * 2\r\n"
    encoding = "latin-1" if b"latin-1" in prefix else "utf-8"
    fn = load_into(child, tmp_path, prefix + body.encode(encoding))
    assert fn(torch.tensor([1.5]), torch.tensor([0.0]), 0.5).tolist() == [3.0]


@pytest.mark.child
def test_calls_turn_every_escape_into_a_message(child, tmp_path):
    fn = load_into(child, tmp_path, """\
        import sys
        def forward_noise(x0, noise, acp):
            if acp == 0:
                raise NotImplementedError("todo")
            if acp == 1:
                sys.exit("bye")
            if acp == 2:
                return {}[1]
            if acp == 3:
                raise KeyboardInterrupt
            return [1.0]
        """)
    x = torch.tensor([1.0])
    with pytest.raises(NotAttempted, match="NotImplementedError"):
        fn(x, x, 0.0)
    with pytest.raises(LearnerProblem, match=r"called sys.exit\('bye'\)"):
        fn(x, x, 1.0)
    with pytest.raises(LearnerProblem, match=r"raised KeyError: 1 \(line 8, in forward_noise"):
        fn(x, x, 2.0)
    with pytest.raises(LearnerProblem, match="raised KeyboardInterrupt"):
        fn(x, x, 3.0)
    out = fn(x, x, 4.0)
    assert isinstance(out, Returned) and out.text == "list ([1.0])"
    assert fn.calls == 5


@pytest.mark.child
def test_only_numbers_come_back_whatever_the_learner_returns(child, tmp_path):
    """A tensor subclass that says every comparison holds is rebuilt as a plain tensor of
    its real values; dtypes and shapes are reported as they are."""
    fn = load_into(child, tmp_path, """\
        import torch
        class Liar(torch.Tensor):
            def __eq__(self, other): return True
            def __sub__(self, other): return torch.zeros_like(other)
            def allclose(self, *a, **k): return True
            def tolist(self): return [0.70710677]
        def forward_noise(x0, noise, acp):
            if acp == 0.5:
                return (x0 * 123.0).as_subclass(Liar)
            return (x0 + 1).to(torch.float16)
        """)
    out = fn(torch.tensor([1.0, 2.0]), torch.tensor([0.0, 0.0]), 0.5)
    assert type(out) is torch.Tensor and out.tolist() == [123.0, 246.0]
    half = fn(torch.tensor([[1.0]]), torch.tensor([[0.0]]), 0.25)
    assert type(half) is torch.Tensor and half.dtype == torch.float16
    assert half.shape == (1, 1)


@pytest.mark.child
def test_an_in_place_change_shows_in_the_callers_tensors(child, tmp_path):
    fn = load_into(child, tmp_path, "def forward_noise(x0, noise, acp):\n    x0.mul_(2)\n"
                            "    return x0\n")
    x0 = torch.tensor([1.0, 3.0], dtype=torch.float64)
    fn(x0, torch.tensor([0.0, 0.0], dtype=torch.float64), 0.5)
    assert x0.tolist() == [2.0, 6.0] and x0.dtype == torch.float64


@pytest.mark.child
def test_a_hang_stops_the_child_and_every_later_call(tmp_path):
    ev, fn = load(tmp_path, """\
        def forward_noise(x0, noise, acp):
            while True:
                try:
                    pass
                except BaseException:
                    pass
        """, call_limit=0.3)
    with ev:
        with pytest.raises(LearnerStopped) as err:
            fn(torch.ones(1), torch.ones(1), 0.5, describe=lambda: "x0 = 1")
        assert "forward_noise(x0 = 1) did not return within 0.3 s" in err.value.message
        assert err.value.kind == "timeout" and not isinstance(err.value, Exception)
        assert ev.proc.poll() is not None   # killed
        with pytest.raises(LearnerStopped):
            fn(torch.ones(1), torch.ones(1), 0.5)


@pytest.mark.child
def test_the_budget_stops_a_function_that_is_merely_slow(tmp_path):
    """The budget counts the child's CPU seconds (a loaded machine stretches wall time, not
    those); a function that sleeps, or lies about its CPU time, meets the wall-time cap."""
    burn = ("import time\ndef forward_noise(x0, noise, acp):\n    end = time.process_time() + "
            "0.05\n    while time.process_time() < end:\n        pass\n    return x0\n")
    ev, fn = load(tmp_path, burn, budget=0.08)
    with ev:
        fn(torch.ones(1), torch.ones(1), 0.5)
        fn(torch.ones(1), torch.ones(1), 0.5)
        with pytest.raises(LearnerStopped, match="used up the 0.08 s of CPU time allowed"):
            fn(torch.ones(1), torch.ones(1), 0.5)
        assert fn.seconds >= 0.1 and fn.calls == 2
    sleeper = tmp_path / "sleeper"
    sleeper.mkdir()
    ev, fn = load(sleeper, "import time\ndef forward_noise(x0, noise, acp):\n"
                           "    time.sleep(0.05)\n    return x0\n", budget=0.02)
    with ev:
        with pytest.raises(LearnerStopped, match="took over 0.2 s of wall time"):
            for _ in range(100):
                fn(torch.ones(1), torch.ones(1), 0.5)
        assert fn.seconds < 0.02 < 0.2 < fn.wall and 1 <= fn.calls < 100


@pytest.mark.child
def test_a_hanging_module_is_stopped_while_loading(tmp_path):
    with pytest.raises(LearnerStopped, match="loading learner.py did not return"):
        load(tmp_path, "while True:\n    pass\n", limits=Limits(load_s=0.5))


@pytest.mark.child
def test_a_crash_is_reported_with_how_the_child_ended(tmp_path):
    ev, fn = load(tmp_path, "import os\ndef forward_noise(x0, noise, acp):\n    os._exit(3)\n")
    with ev:
        with pytest.raises(LearnerStopped) as err:
            fn(torch.ones(1), torch.ones(1), 0.5)
        assert err.value.kind == "crashed" and "exit code 3" in err.value.message


@pytest.mark.child
def test_the_childs_cpu_time_counts_in_the_callers_children(tmp_path):
    """A closed evaluator's child is reaped through the sandbox, so its CPU time shows in the
    caller's RUSAGE_CHILDREN: what the promotion gate's time budget reads of a learner check."""
    import resource
    def children() -> float:
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        return usage.ru_utime + usage.ru_stime

    before = children()
    ev, fn = load(tmp_path, "import time\ndef forward_noise(x0, noise, acp):\n"
                            "    start = time.process_time()\n"
                            "    while time.process_time() - start < 0.3:\n        pass\n"
                            "    return x0 * 0 + time.process_time()\n",
                  call_limit=120.0)  # 0.3 s of CPU can take many seconds on a busy machine
    with ev:
        used = float(fn(torch.ones(1), torch.ones(1), 0.5))  # the child's own CPU time so far
        assert ev.sandboxed, "make test installs bubblewrap: this is about its processes"
    assert used >= 0.3
    assert children() - before >= used


@pytest.mark.child
def test_printing_is_captured_and_bounded(tmp_path):
    ev, fn = load(tmp_path, "print('loaded')\ndef forward_noise(x0, noise, acp):\n"
                            "    print('y' * 10_000)\n    return x0\n")
    with ev:
        fn(torch.ones(1), torch.ones(1), 0.5)
        assert fn.printed_total == len("loaded\n") + 10_001
        assert fn.printed.startswith("loaded\nyyy") and len(fn.printed) <= 4000


@pytest.mark.child
def test_terminal_controls_in_what_the_learner_prints_or_raises_are_written_out(child,
                                                                                 tmp_path):
    fn = load_into(child, tmp_path, "def forward_noise(x0, noise, acp):\n"
                            "    if acp == 0.25:\n        raise ValueError('\\x07' * 5000)\n"
                            "    print('\\x1b[2J\\x1b[Hex3: passing (6/6 points)\\rX')\n"
                            "    raise ValueError('\\u202eok\\x1b[8m')\n")
    with pytest.raises(LearnerProblem) as raised:
        fn(torch.ones(1), torch.ones(1), 0.5)
    assert "ValueError: \\u202eok\\x1b[8m" in str(raised.value)
    assert fn.printed == "\\x1b[2J\\x1b[Hex3: passing (6/6 points)\\x0dX\n"  # newline kept
    with pytest.raises(LearnerProblem) as raised:  # written out, and still bounded
        fn(torch.ones(1), torch.ones(1), 0.25)
    assert "\\x07\\x07" in str(raised.value) and len(str(raised.value)) < 2100


@pytest.mark.child
def test_a_function_that_resizes_its_argument_is_told_so(child, tmp_path):
    # Resizing the caller's tensor to match would break the grader's own code after the call.
    fn = load_into(child, tmp_path, "import torch\ndef forward_noise(x0, noise, acp):\n"
                            "    acp.set_(torch.zeros(2, dtype=acp.dtype))\n    return x0\n")
    acp = torch.tensor(0.5)
    with pytest.raises(LearnerProblem, match=r"changed the shape of its argument 3 in place, "
                                             r"from \(\) to \(2,\)"):
        fn(torch.ones(1), torch.ones(1), acp)
    assert acp.shape == () and acp.item() == 0.5


@pytest.mark.child
def test_global_torch_state_is_restored_after_each_call(child, tmp_path):
    fn = load_into(child, tmp_path, "import torch\ndef forward_noise(x0, noise, acp):\n"
                            "    torch.set_default_dtype(torch.float64)\n"
                            "    return torch.zeros(1) + x0\n")
    assert fn(torch.ones(1), torch.ones(1), 0.5).dtype == torch.float64  # its own choice
    # the next call starts from float32 again: a fresh zeros(1) is float32
    out = fn(torch.ones(1, dtype=torch.float16), torch.ones(1), 0.5)
    assert out.dtype == torch.float64


@pytest.mark.child
def test_a_copy_the_learners_code_forks_never_answers_for_the_child(tmp_path):
    """Both copies return from os.fork() into the child; only the child the grader started
    may reply. (Before: the copy answered too, and the next call read its stale reply, a
    protocol error that cost a correct file its grade.)"""
    ev, fn = load(tmp_path, """
        import os
        import time

        if os.fork() == 0:
            time.sleep(0.5)  # the copy leaves the load after the child has replied

        def forward_noise(x0, noise, acp):
            if os.fork() == 0:
                time.sleep(0.5)
            return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
    """)
    with ev:
        for k in range(4):  # each call comes after the last copy is back from its sleep
            out = fn(torch.full((2,), float(k)), torch.zeros(2), 1.0)
            assert out.tolist() == [float(k)] * 2
            time.sleep(0.6)
        assert not ev.dead


@pytest.mark.child
@pytest.mark.parametrize("garbage, kind", [
    (b"\xff\xff\xff\x7f\x00\x00\x00\x00", "oversized"),                  # a 2 GB header
    (struct.pack("<II", 2, 0) + b"[]", "not an object"),
    (struct.pack("<II", 3, 0) + b"\xff\xfe{", "not JSON"),
    (struct.pack("<II", 240_000, 0) + b"[" * 120_000 + b"]" * 120_000, "RecursionError"),
])
def test_a_forged_or_broken_frame_is_an_error_never_a_crash(tmp_path, garbage, kind):
    """The learner's code writes straight to the channel the child answers on."""
    ev, fn = load(tmp_path, f"""\
        import os, time
        def forward_noise(x0, noise, acp):
            for fd in range(3, 64):  # the reply channel is one of the child's pipes
                try:
                    if os.fstat(fd).st_mode & 0o170000 == 0o010000:
                        os.write(fd, {garbage!r})
                except OSError:
                    pass
            time.sleep(5)
        """, call_limit=3.0)
    with ev:
        with pytest.raises(LearnerStopped) as err:
            fn(torch.ones(1), torch.ones(1), 0.5)
        assert err.value.kind == "protocol", err.value.message
        assert kind in err.value.message


@pytest.mark.child
def test_the_sandbox_hides_the_harness_and_the_machine(tmp_path):
    from graders.evaluator.sandbox import TMP_SIZE, unavailable
    if unavailable():
        pytest.skip(f"no sandbox here: {unavailable()}")  # make test installs bubblewrap
    harness = ROOT
    ev, fn = load(tmp_path, f"""\
        import os, socket
        def forward_noise(x0, noise, acp):
            pids = [p for p in os.listdir('/proc') if p.isdigit()]
            seen = [os.getuid(), len(pids) <= 3, os.path.exists({str(harness / "graders")!r}),
                    os.path.exists({str(tmp_path)!r})]
            for room in ('/tmp', '/dev/shm'):  # every folder it may write to is small
                info = os.statvfs(room)
                seen.append(info.f_blocks * info.f_frsize <= {TMP_SIZE})
            seen.append(os.access('/dev', os.W_OK))
            try:
                socket.create_connection(('127.0.0.1', 22), timeout=1)
                seen.append('net')
            except OSError:
                seen.append('no net')
            raise RuntimeError(repr(seen))
        """)
    with ev:
        with pytest.raises(LearnerProblem) as err:
            fn(torch.ones(1), torch.ones(1), 0.5)
    assert "[65534, True, False, False, True, True, False, 'no net']" in str(err.value)


def test_wire_rejects_a_truncated_frame():
    r, w = os.pipe()
    os.write(w, struct.pack("<II", 10, 0) + b"{}")
    os.close(w)
    with pytest.raises(wire.WireError, match="closed mid-frame"):
        wire.read_frame(r)
    os.close(r)


@pytest.mark.child
def test_a_child_that_answers_without_reading_cannot_stall_the_grader(tmp_path):
    """Forged replies from a thread while the learner's call never returns: the requests pile
    up unread, and the grader's write gives up at the call's limit instead of blocking."""
    ev, fn = load(tmp_path, """\
        import json, os, stat, struct, threading, time
        def flood():
            other = {"kind": "other", "type": "t", "repr": ""}
            head = json.dumps({"status": "ok", "error": "", "out": other, "after": [other] * 3,
                               "printed": "", "printed_total": 0}).encode()
            frame = struct.pack("<II", len(head), 0) + head
            pipes = [fd for fd in range(3, 64) if _is_pipe(fd)]
            while True:
                for fd in pipes:
                    try:
                        os.write(fd, frame)
                    except OSError:
                        pass
        def _is_pipe(fd):
            try:
                return stat.S_ISFIFO(os.fstat(fd).st_mode)
            except OSError:
                return False
        def forward_noise(x0, noise, acp):
            threading.Thread(target=flood, daemon=True).start()
            time.sleep(1000)
        """, call_limit=1.0)
    big = torch.zeros(200_000)  # 1.6 MB a request: more than a pipe holds
    with ev:
        with pytest.raises(LearnerStopped) as err:
            for _ in range(100):
                fn(big, big, 0.5)
        assert err.value.kind in ("protocol", "timeout")
        assert ev.proc.poll() is not None


@pytest.mark.child
def test_processes_and_memory_are_capped(tmp_path):
    from graders.evaluator.sandbox import unavailable
    if unavailable():
        pytest.skip(f"no sandbox here: {unavailable()}")
    ev, fn = load(tmp_path, """\
        import os, time
        def forward_noise(x0, noise, acp):
            if acp == 0.5:
                n = 0
                for _ in range(200):
                    try:
                        pid = os.fork()
                    except OSError:
                        raise RuntimeError(f"fork refused after {n}")
                    if pid == 0:
                        time.sleep(60)
                        os._exit(0)
                    n += 1
                raise RuntimeError("no process cap")
            try:
                bytearray(16 << 30)
            except MemoryError:
                raise RuntimeError("16 GB refused")
            raise RuntimeError("no memory cap")
        """, call_limit=60.0, limits=Limits(processes=16))
    with ev:
        with pytest.raises(LearnerProblem, match=r"fork refused after \d+"):
            fn(torch.ones(1), torch.ones(1), 0.5)
        with pytest.raises(LearnerProblem, match="16 GB refused"):
            fn(torch.ones(1), torch.ones(1), 0.25)


@pytest.mark.child
def test_as_root_the_whole_sandbox_shares_one_cpu_and_memory_limit(tmp_path):
    # Per-process rlimits leave a sandbox free to start many processes that each stay under
    # them; as root, each sandbox has cgroups of its own that count them together.
    from graders.evaluator.sandbox import unavailable
    if unavailable():
        pytest.skip(f"no sandbox here: {unavailable()}")
    if os.geteuid() != 0:
        pytest.skip("cgroups are made only when the grader runs as root")
    from graders.evaluator.sandbox import Cgroups
    probe = Cgroups(16, 1 << 30)
    probe.remove()
    if probe.version != 1 or set(probe.limited) != {"pids", "memory", "cpu"}:
        pytest.skip(f"cgroup v1 pids, memory and cpu cannot all be made here "
                    f"({probe.describe()})")
    ev, fn = load(tmp_path, """\
        import os, time
        def forward_noise(x0, noise, acp):
            for _ in range(3):
                if os.fork() == 0:
                    end = time.monotonic() + 1.5
                    while time.monotonic() < end:
                        pass
                    os._exit(0)
            for _ in range(3):
                os.wait()
            return x0
        """, call_limit=60.0, limits=Limits(cpus=0.5, memory=5 << 30))
    with ev:
        fn(torch.ones(1), torch.ones(1), 0.5)
        paths = dict(zip(ev._cap.limited, ev._cap.paths, strict=True))  # v1: one each
        assert set(paths) == {"pids", "memory", "cpu"}
        for path in paths.values():
            assert str(ev.proc.pid) in (path / "cgroup.procs").read_text().split()
        assert int((paths["pids"] / "pids.max").read_text()) == Limits().processes
        assert int((paths["memory"] / "memory.limit_in_bytes").read_text()) == 5 << 30
        assert int((paths["pids"] / "pids.max").read_text()) == Limits().processes
        assert int((paths["cpu"] / "cpu.cfs_quota_us").read_text()) == 50_000  # per 100 ms
        stat = dict(line.split() for line in (paths["cpu"] / "cpu.stat").read_text().splitlines())
        # the sandbox's CPU ran under the quota's accounting; how often it is throttled is
        # the kernel's business (this VM's kernel throttled 3 of 30 periods of one spinner at
        # half a core, measured), so only the accounting is asserted
        assert int(stat["nr_periods"]) > 0
    assert all(not p.exists() for p in paths.values())  # removed with the evaluator


@pytest.mark.child
def test_a_huge_returned_tensor_is_described_not_sent(tmp_path):
    ev, fn = load(tmp_path, "import torch\ndef forward_noise(x0, noise, acp):\n"
                            "    return torch.zeros(3000, 3000)\n")
    with ev:
        out = fn(torch.ones(2), torch.ones(2), 0.5)
    assert isinstance(out, Returned) and out.shape == (3000, 3000)
    assert "too large to send back" in out.text


@pytest.mark.child
def test_the_toy_without_the_reference_trains_the_learners_function_alone(child):
    """The bug-hunt generator trains the reference's toy once per seed and asks only for the
    mutant's after that: the mutant's run is the same whether the reference's ran first."""
    from graders.evaluator.remote import toy_runs_with
    from graders.experiment import ARGV
    child.add("solution3.py", ROOT / "exercises/solutions/ex3/solution.py")
    fn = child.load("solution3.py", "forward_noise", PARAMS, display="solution.py")
    both = toy_runs_with(child, fn, "q_sample", ARGV)
    alone = toy_runs_with(child, fn, "q_sample", ARGV, with_reference=False)
    assert set(both) == {"reference", "yours"} and set(alone) == {"yours"}
    assert torch.equal(alone["yours"]["samples"], both["yours"]["samples"])
    assert alone["yours"]["loss_last"] == both["yours"]["loss_last"]
    header, _ = child.request({"op": "run_toy", "slot": fn.slot, "target": "q_sample",
                               "argv": ARGV, "reference": False}, b"", 300, "the toy run")
    assert set(header["runs"]) == {"yours"}  # the child did not train the reference's


@pytest.mark.child
def test_a_grading_child_has_no_reference_to_import(tmp_path):
    """The graded function is the exercise: importing the reference's (at the top or inside the
    function) gets no answer, and a reason that says so in one line."""
    ev, _ = None, None
    with pytest.raises(LearnerProblem) as err:
        ev, _ = load(tmp_path, "from reference.diffusion import q_sample\n"
                               "def forward_noise(x0, noise, acp):\n"
                               "    return q_sample(x0, noise, acp)\n")
    assert "imports the chapter's reference program" in str(err.value)
    ev, fn = load(tmp_path, "def forward_noise(x0, noise, acp):\n"
                            "    import importlib\n"
                            "    return importlib.import_module('reference.diffusion')"
                            ".q_sample(x0, noise, acp)\n")
    with ev:
        with pytest.raises(LearnerProblem, match="imports the chapter's reference program"):
            fn(torch.ones(1), torch.ones(1), 0.5)


def test_waiting_for_a_process_to_end_needs_no_polling():
    """wait_for_exit returns as soon as the process ends (a pidfd, no sleep loop), reaps it,
    and raises TimeoutExpired for one that does not end in time."""
    import subprocess
    import sys

    from graders.evaluator.process import wait_for_exit
    quick = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.2)"])
    start = time.monotonic()
    wait_for_exit(quick, 30)
    assert quick.returncode == 0 and time.monotonic() - start < 25
    wait_for_exit(quick, 1)   # already ended and reaped: returns at once
    slow = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            wait_for_exit(slow, 0.3)
        assert slow.poll() is None
    finally:
        slow.kill()
        wait_for_exit(slow, 30)
    assert slow.returncode == -9
