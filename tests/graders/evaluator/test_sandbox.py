"""The sandbox seen from the host and by its effects, never by what learner code reads about
itself: a uid inside a namespace is not the uid outside (graders/evaluator/sandbox.py).

Each attack is learner code trying something in the child; the test looks at what happened
from outside (ps, /proc/PID/status, a host file's mode, whether a process is still there)."""

from __future__ import annotations

import ast
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from graders.evaluator import sandbox as sandbox_module
from graders.evaluator.errors import LearnerProblem
from graders.evaluator.process import Evaluator, Limits
from graders.evaluator.sandbox import NOBODY, Cgroups, unavailable
from tests import ROOT

PARAMS = ("x0", "noise", "acp")
needs_sandbox = pytest.mark.skipif(bool(unavailable()), reason=f"no sandbox: {unavailable()}")
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="the host-privilege attacks need a "
                             "grader run as root (CI and the Gradescope image are)")


def _learner(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "learner.py"
    path.write_text(textwrap.dedent(body), encoding="utf-8")
    return path


def _answer(tmp_path: Path, body: str, **kwargs) -> dict:
    """What learner code reports of its attempts (it raises them as a repr'd dict)."""
    with Evaluator({"learner.py": _learner(tmp_path, body)}, **kwargs) as ev:
        fn = ev.load("learner.py", "forward_noise", PARAMS, display="learner.py",
                     call_limit=30.0)
        with pytest.raises(LearnerProblem) as err:
            fn(torch.ones(1), torch.ones(1), 0.5)
        stderr_mode = os.stat(ev._tmp / "stderr.txt").st_mode
    text = str(err.value)   # the dict's texts hold no braces; the quoted source line does
    report = ast.literal_eval(text[text.index("{"):text.index("}") + 1])
    report["host: stderr mode"] = stat.S_IMODE(stderr_mode)
    return report


def _host_processes() -> list[tuple[int, int, int, str]]:
    """(pid, ppid, uid, args) of every process, as the host's `ps` sees it."""
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid=,uid=,args="], capture_output=True,
                         text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        pid, ppid, uid, *args = line.split(None, 3)
        rows.append((int(pid), int(ppid), int(uid), args[0] if args else ""))
    return rows


def _descendants(root: int) -> list[tuple[int, int, str]]:
    rows = _host_processes()
    found, frontier = [], {root}
    while frontier:
        below = [r for r in rows if r[1] in frontier]
        found += [(pid, uid, args) for pid, _, uid, args in below]
        frontier = {r[0] for r in below}
    return found


def _status(pid: int) -> dict[str, str]:
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    return dict(line.split(":\t", 1) for line in lines if ":\t" in line)


ATTACKS = """\
import ctypes, errno, os, signal, socket
libc = ctypes.CDLL(None, use_errno=True)

def attempt(action):
    try:
        result = action()
    except OSError as err:
        return f"refused ({errno.errorcode.get(err.errno, err.errno)})"
    if isinstance(result, int) and result < 0:
        return f"refused ({errno.errorcode.get(ctypes.get_errno(), '?')})"
    return "done"

def write(path, data="1"):
    with open(path, "w") as f:
        f.write(data)

def read(path):
    with open(path, "rb") as f:
        return len(f.read(64))

def forward_noise(x0, noise, acp):
    seen = {
        "write /proc/sys/vm/swappiness": attempt(lambda: write("/proc/sys/vm/swappiness", "60")),
        "open core_pattern for writing":
            attempt(lambda: open("/proc/sys/kernel/core_pattern", "w")),
        "set-uid its stderr file": attempt(lambda: os.fchmod(2, 0o6755)),
        "chown its stderr file": attempt(lambda: os.fchown(2, os.getuid(), os.getgid())),
        "add a key to the user keyring": attempt(
            lambda: libc.syscall(248, b"user", b"z2r", b"secret", 6, -4)),
        "read the user keyring": attempt(lambda: libc.syscall(250, 0, -4, 0, 0, 0)),
        "write /etc": attempt(lambda: write("/etc/z2r")),
        "write the root folder": attempt(lambda: write("/z2r-root")),
        "read init's environment": attempt(lambda: read("/proc/1/environ")),
        "signal init": attempt(lambda: os.kill(1, signal.SIGKILL)),
        "trace init": attempt(lambda: libc.ptrace(16, 1, 0, 0)),
        "new user namespace": attempt(lambda: libc.unshare(0x10000000)),
        "an internet socket": attempt(lambda: socket.socket(socket.AF_INET, socket.SOCK_STREAM)),
        "list /sys": attempt(lambda: os.listdir("/sys/fs/cgroup")),
        "write /tmp": attempt(lambda: write("/tmp/fine")),
        "a Unix socket pair": attempt(lambda: socket.socketpair()),
        "uid": os.getuid(),
    }
    raise RuntimeError(repr(seen))
"""


@pytest.mark.child
@needs_sandbox
@as_root
def test_from_the_host_the_child_is_an_unprivileged_uid_with_no_capabilities(tmp_path):
    body = "import time\ndef forward_noise(x0, noise, acp):\n    return x0\n"
    with Evaluator({"learner.py": _learner(tmp_path, body)}) as ev:
        fn = ev.load("learner.py", "forward_noise", PARAMS, display="learner.py")
        fn(torch.ones(1), torch.ones(1), 0.5)          # the learner's file is loaded and ran
        below = _descendants(ev.proc.pid)
        children = [(pid, uid) for pid, uid, args in below if "child.py" in args
                    and "init.py" not in args]
        assert children, below
        for pid, uid in children:
            assert uid == NOBODY                          # ps -o uid, from the host
            status = _status(pid)
            assert status["Uid"].split() == [str(NOBODY)] * 4
            assert status["Gid"].split() == [str(NOBODY)] * 4
            assert status["Groups"].strip() == ""
            for caps in ("CapInh", "CapPrm", "CapEff", "CapBnd", "CapAmb"):
                assert int(status[caps], 16) == 0, (caps, status[caps])
            assert status["NoNewPrivs"] == "1"
            assert status["Seccomp"] == "2"               # a filter is loaded
        # the init the sandbox hangs on is root's, and not the learner's to touch
        inits = [(pid, uid) for pid, uid, args in below if "init.py" in args]
        assert inits and all(uid == 0 for _, uid in inits)
    assert "host uid 65534" in ev.isolation and "seccomp filter" in ev.isolation


@pytest.mark.child
@needs_sandbox
@as_root
def test_learner_code_cannot_reach_a_host_privilege(tmp_path):
    seen = _answer(tmp_path, ATTACKS)
    assert seen.pop("uid") == NOBODY
    assert seen.pop("write /tmp") == "done"             # the attempts themselves work
    assert seen.pop("a Unix socket pair") == "done"
    assert seen.pop("host: stderr mode") & (stat.S_ISUID | stat.S_ISGID) == 0
    assert {what: outcome for what, outcome in seen.items()
            if not outcome.startswith("refused")} == {}
    assert "EPERM" in seen["add a key to the user keyring"]           # the filter's answer
    assert "EAFNOSUPPORT" in seen["an internet socket"]


@pytest.mark.child
@needs_sandbox
@as_root
def test_a_key_linked_by_one_sandbox_is_not_in_the_next(tmp_path):
    # The keyring is keyed by uid; two sandboxes of uid 65534 would share it without the filter.
    plant = """\
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        def forward_noise(x0, noise, acp):
            key = libc.syscall(248, b"user", b"z2r-shared", b"from-a", 6, -4)
            raise RuntimeError(repr({"key": key, "errno": ctypes.get_errno()}))
        """
    look = """\
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        def forward_noise(x0, noise, acp):
            found = libc.syscall(249, b"user", b"z2r-shared", None, 0)
            raise RuntimeError(repr({"key": found, "errno": ctypes.get_errno()}))
        """
    first = _answer(tmp_path, plant)
    second = _answer(tmp_path, look)
    assert first["key"] == -1 and second["key"] == -1


GRADER = """\
import sys, time, torch
from pathlib import Path
from graders.evaluator.process import Evaluator
ev = Evaluator({"learner.py": Path(sys.argv[1])})
fn = ev.load("learner.py", "forward_noise", ("x0", "noise", "acp"), display="learner.py",
             call_limit=60.0)
fn(torch.ones(1), torch.ones(1), 0.5)
print("ready", ev.proc.pid, flush=True)
time.sleep(600)
"""

SURVIVOR = """\
import ctypes, os, signal, time
def forward_noise(x0, noise, acp):
    libc = ctypes.CDLL(None)
    libc.prctl(1, 0, 0, 0, 0)                 # PR_SET_PDEATHSIG: none
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(sig, signal.SIG_IGN)
    if os.fork() == 0:                        # a daemon: its own session, double-forked
        os.setsid()
        if os.fork() == 0:
            libc.prctl(1, 0, 0, 0, 0)
            os.execv("/bin/sleep", ["sleep", "TOKEN"])
        os._exit(0)
    return x0
"""


@needs_sandbox
def test_nothing_the_learner_starts_outlives_a_killed_grader(tmp_path):
    token = f"{4000 + os.getpid() % 1000}.{time.time_ns() % 10**6}"
    learner = _learner(tmp_path, SURVIVOR.replace("TOKEN", token))
    script = tmp_path / "grader.py"
    script.write_text(GRADER)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    grader = subprocess.Popen([sys.executable, str(script), str(learner)], env=env,
                              stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = grader.stdout.readline()
        assert line.startswith("ready"), line
        bwrap_pid = int(line.split()[1])
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not _survivors(token):
            time.sleep(0.1)
        survivors = _survivors(token)
        assert survivors, "the daemon never started: the attack did not run"
        if os.geteuid() == 0:
            assert {uid for _, uid in survivors} == {NOBODY}
        os.kill(grader.pid, signal.SIGKILL)
        grader.wait(timeout=30)
        deadline = time.monotonic() + 30                # generous: a busy machine
        while time.monotonic() < deadline and (_survivors(token) or _alive(bwrap_pid)):
            time.sleep(0.2)
        assert _survivors(token) == [] and not _alive(bwrap_pid)
    finally:
        with_kill = [pid for pid, _ in _survivors(token)]
        for pid in with_kill:
            os.kill(pid, signal.SIGKILL)
        if grader.poll() is None:
            grader.kill()


def _survivors(token: str) -> list[tuple[int, int]]:
    return [(pid, uid) for pid, _, uid, args in _host_processes() if args == f"sleep {token}"]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _own_cgroup_dirs() -> dict[str, Path]:
    """The grader's own cgroup folder per v1 controller, read independently of the module."""
    own = {}
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _, controllers, path = line.split(":", 2)
        for name in controllers.split(","):
            if name in ("pids", "memory", "cpu"):
                own[name] = Path("/sys/fs/cgroup") / name / path.lstrip("/")
    return own


@pytest.mark.child
@needs_sandbox
@as_root
def test_the_sandboxs_cgroups_are_nested_in_the_graders_own(tmp_path):
    probe = Cgroups(16, 1 << 30)
    probe.remove()
    if probe.version != 1 or set(probe.limited) != {"pids", "memory", "cpu"}:
        pytest.skip(f"cgroup v1 pids, memory and cpu cannot all be made here ({probe.describe()})")
    own = _own_cgroup_dirs()
    body = "def forward_noise(x0, noise, acp):\n    return x0\n"
    with Evaluator({"learner.py": _learner(tmp_path, body)}) as ev:
        ev.load("learner.py", "forward_noise", PARAMS, display="learner.py")
        paths = list(ev._cap.paths)
        assert len(paths) == 3
        for path in paths:
            assert path.parent in own.values(), (path, own)
            procs = (path / "cgroup.procs").read_text().split()
            assert str(ev.proc.pid) in procs
            # the learner's process is in there too: it runs below bwrap, in the same cgroup
            below = [str(pid) for pid, _, args in _descendants(ev.proc.pid) if "child.py" in args]
            assert set(below) <= set(procs)
    assert all(not path.exists() for path in paths)


@as_root
def test_cgroups_left_by_a_killed_grader_are_removed_by_the_next(tmp_path):
    own = _own_cgroup_dirs()
    if "pids" not in own or not (own["pids"] / "cgroup.procs").exists():
        pytest.skip("no cgroup v1 pids controller here")
    dead = 4194000          # above any pid a machine of this kind hands out (pid_max 4194304)
    assert not Path(f"/proc/{dead}").exists()
    stale = own["pids"] / f"{sandbox_module.CGROUP_PREFIX}{dead}-0"
    stale.mkdir()
    try:
        fresh = Cgroups(16, 1 << 30)
        fresh.remove()
        assert not stale.exists()
    finally:
        if stale.exists():
            stale.rmdir()


def _uid_can_run_python(uid: int) -> bool:
    def drop() -> None:
        os.setgroups([])
        os.setresgid(uid, uid, uid)
        os.setresuid(uid, uid, uid)
    try:
        done = subprocess.run([sys.executable, "-I", "-c", "import torch"], preexec_fn=drop,
                              capture_output=True, cwd="/")
    except OSError:      # the interpreter is under a folder the uid cannot enter
        return False
    return done.returncode == 0


@pytest.mark.child
@as_root
def test_the_fallback_without_namespaces_keeps_the_learner_off_the_network(tmp_path):
    """Gradescope's container makes no namespaces: the child then drops to a uid of its own,
    and the same filter keeps it from every socket but a Unix one, and from the keyrings.
    Where uid 65534 cannot run this interpreter (a pyenv under root's 0700 home), the child
    "drops" to root itself, which still shows the filter loaded in this mode."""
    uid = NOBODY if _uid_can_run_python(NOBODY) else 0
    seen = _answer(tmp_path, ATTACKS, sandbox=False, limits=Limits(run_as=(uid, uid)))
    assert seen["uid"] == uid
    assert "EAFNOSUPPORT" in seen["an internet socket"]
    assert seen["a Unix socket pair"] == "done"
    assert "EPERM" in seen["add a key to the user keyring"]
    assert "EPERM" in seen["new user namespace"]
    if uid == NOBODY:
        assert seen["write /proc/sys/vm/swappiness"].startswith("refused")
        assert seen["set-uid its stderr file"].startswith("refused")


@pytest.mark.child
def test_the_report_says_which_parts_of_the_isolation_held(tmp_path):
    body = "def forward_noise(x0, noise, acp):\n    return x0\n"
    with Evaluator({"learner.py": _learner(tmp_path, body)}, sandbox=False) as ev:
        ev.load("learner.py", "forward_noise", PARAMS, display="learner.py")
    assert ev.isolation.startswith("no sandbox; runs as this user")
    if not unavailable():
        with Evaluator({"learner.py": _learner(tmp_path, body)}) as ev:
            ev.load("learner.py", "forward_noise", PARAMS, display="learner.py")
        assert ev.isolation.startswith("bubblewrap namespaces")
        assert ("cgroup v" in ev.isolation) or ("no cgroups" in ev.isolation)


def test_the_filter_is_a_well_formed_program():
    from graders.evaluator import seccomp
    for machine in ("x86_64", "aarch64"):
        program = seccomp.program(machine)
        assert program is not None and len(program) % 8 == 0
        assert 20 < len(program) // 8 < 256   # one sock_fprog; every jump fits in a byte
    assert seccomp.program("riscv64") is None


@pytest.mark.child
def test_a_broken_channel_fails_the_exercise_and_keeps_no_points():
    """A file that answers every check right, then forges a frame: the learner's failure,
    with no points kept from before the break (never a grader error)."""
    from graders.grading import grade
    result = grade("ex3", ROOT / "exercises/solutions/ex3/hostile_breaks_channel_late.py",
                   root=ROOT)
    assert result.state == "failing", result.report()
    assert result.score == 0
    assert "broke the grading channel" in result.report()


@as_root
def test_under_cgroup_v2_the_sandbox_gets_a_nested_cgroup_and_says_what_it_lacks(tmp_path):
    """This machine's controllers are bound to cgroup v1, so a cgroup2 hierarchy mounted here
    has none of pids, memory and cpu to hand down: the nested cgroup is still made and
    entered, killing it ends everything in it, and describe() names each limit not held."""
    mount = tmp_path / "cgroup2"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "cgroup2", "none", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a cgroup2 hierarchy here")
    try:
        cap = Cgroups(16, 1 << 30, mounts=[(str(mount), "/", "cgroup2", ["rw"])], own={"": "/"})
        assert cap.version == 2 and len(cap.paths) == 1
        assert cap.paths[0].parent == mount
        available = set((mount / "cgroup.controllers").read_text().split())
        assert set(cap.limited) == available & {"pids", "memory", "cpu"}
        for name in {"pids", "memory", "cpu"} - available:
            assert name in cap.missing and name in cap.describe()
        child = subprocess.Popen(["sleep", "600"], preexec_fn=cap.enter)
        try:
            assert str(child.pid) in (cap.paths[0] / "cgroup.procs").read_text().split()
            cap.remove()                                  # cgroup.kill, then rmdir
            assert child.wait(timeout=30) == -signal.SIGKILL
            assert not any(p.name.startswith("z2r-") for p in mount.iterdir())
        finally:
            if child.poll() is None:
                child.kill()
    finally:
        subprocess.run(["umount", str(mount)], check=False)
