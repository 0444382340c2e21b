"""The sandbox an evaluator child runs in: bubblewrap (Debian package `bubblewrap`).

Each child gets its own user, PID, mount, IPC, UTS, cgroup and network namespaces, runs as
uid/gid 65534 (nobody), and sees only a read-only view of the system libraries, the Python
installation and venv, and the evaluator's own folder (`child.py`, `wire.py`), plus a private
scratch folder holding the one copy of what it grades. It may write only to a /tmp and a
/dev/shm of TMP_SIZE each. It does not see the harness tree, the class folder, other
submissions or the grader's processes. When the grader dies the sandbox dies
(`--die-with-parent`), and when the sandbox's first process dies every process in its PID
namespace dies with it, so nothing a submission starts outlives its evaluator.

That first process is the child itself (`--as-pid-1`, no reaper of bwrap's between them), so
bwrap reaps it and its CPU time reaches the grader's children's time, as a learner's check
costs it. As its namespace's PID 1, a signal it sends itself without a handler (SIGKILL,
SIGTERM) does nothing; a fault, or any signal from outside, still ends it.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NOBODY = 65534
SCRATCH = "/scratch"          # where the child's private folder appears inside the sandbox
EVALUATOR = "/z2r/evaluator"  # where graders/evaluator/ appears
LIBRARY = "/z2r/lib"          # where the importable library (the reference package) appears
TMP_SIZE = 64 << 20           # bytes of the sandbox's writable /tmp, and of its /dev/shm
INSTALL_HINT = "install bubblewrap (Debian/Ubuntu: apt-get install bubblewrap)"
CGROUPS = Path("/sys/fs/cgroup")   # where cgroup v1 mounts its controllers


def _system_paths() -> list[str]:
    paths = ["/usr", "/bin", "/lib", "/lib64", "/lib32", "/libx32", "/sbin"]
    paths += ["/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/localtime",
              "/etc/alternatives"]
    for prefix in {sys.base_prefix, sys.prefix, sys.exec_prefix, sys.base_exec_prefix}:
        paths.append(str(Path(prefix)))
    # the interpreter itself may live elsewhere (a symlinked venv python)
    paths.append(str(Path(os.path.realpath(sys.executable)).parent.parent))
    seen, kept = set(), []
    for path in paths:
        if path not in seen and os.path.exists(path):
            seen.add(path)
            kept.append(path)
    return kept


def command(child_argv: list[str], scratch: Path, evaluator_dir: Path,
            library: dict[str, Path]) -> list[str]:
    """bwrap's command line running `child_argv` inside the sandbox (paths in child_argv are
    the sandbox's: SCRATCH and EVALUATOR)."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        raise RuntimeError(f"the sandbox needs bwrap: {INSTALL_HINT}")
    argv = [bwrap, "--unshare-all", "--unshare-user", "--die-with-parent", "--new-session",
            "--as-pid-1",
            "--uid", str(NOBODY), "--gid", str(NOBODY), "--disable-userns",
            "--cap-drop", "ALL", "--clearenv", "--setenv", "HOME", SCRATCH,
            "--setenv", "PATH", "/usr/bin:/bin", "--setenv", "LANG", "C.UTF-8",
            "--setenv", "OMP_NUM_THREADS", "1", "--setenv", "PYTHONDONTWRITEBYTECODE", "1"]
    # /tmp first: a venv or a checkout under /tmp is then bound on top of it, not hidden by it
    argv += ["--size", str(TMP_SIZE), "--tmpfs", "/tmp", "--proc", "/proc", "--dev", "/dev",
             # bwrap's /dev is a tmpfs the child owns, sized by the machine's memory: the
             # child gets a small /dev/shm of its own, and the rest of /dev read-only
             "--size", str(TMP_SIZE), "--tmpfs", "/dev/shm", "--remount-ro", "/dev"]
    for path in _system_paths():
        argv += ["--ro-bind", path, path]
    argv += ["--ro-bind", str(scratch), SCRATCH,   # the copies, read-only, added as they come
             "--ro-bind", str(evaluator_dir), EVALUATOR]
    for name, path in sorted(library.items()):
        argv += ["--ro-bind", str(path), f"{LIBRARY}/{name}"]
    argv += ["--chdir", SCRATCH, "--"] + child_argv
    return argv


@functools.cache
def unavailable() -> str:
    """'' when a sandbox can be made on this machine, else one line saying why not."""
    if shutil.which("bwrap") is None:
        return f"bubblewrap (bwrap) is not installed: {INSTALL_HINT}"
    # The very command line grading uses (a probe with fewer flags once passed where the
    # real sandbox failed), running an interpreter that does nothing.
    with tempfile.TemporaryDirectory(prefix="z2r-probe-") as scratch:
        os.chmod(scratch, 0o755)
        probe = command([sys.executable, "-I", "-c", "pass"], Path(scratch),
                        Path(__file__).resolve().parent, {})
        return _run_probe(probe)


def _run_probe(probe: list[str]) -> str:
    try:
        done = subprocess.run(probe, capture_output=True, timeout=60, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"bwrap could not start a sandbox ({err})"
    if done.returncode != 0:
        detail = done.stderr.decode("utf-8", "replace").strip().splitlines()
        return ("bwrap is installed but cannot create a sandbox here"
                + (f" ({detail[-1]})" if detail else "")
                + ": it needs unprivileged user namespaces, or run as root")
    return ""


class Cgroups:
    """Limits on everything one sandbox runs, together: at most `processes` processes,
    `memory` bytes of memory (what its processes use, its /tmp and /dev/shm included) and
    `cpus` cores of CPU time. Each is a cgroup of the sandbox's own in cgroup v1's pids,
    memory and cpu controllers, made when the grader runs as root (CI, the Gradescope image,
    an instructor's machine graded as root); a controller that is not mounted is skipped.

    The rlimits the child gets are per process: 16 processes each under the address-space
    limit, or 200 processes spinning in sessions of their own, could still take a machine's
    memory or both its cores from the submissions graded beside them. And RLIMIT_NPROC alone
    does not hold when the grader is root: the sandbox's uid 65534 maps to root outside, which
    the kernel exempts from that limit."""

    PERIOD_US = 100_000   # the CPU quota's period (cgroup v1's default)

    def __init__(self, processes: int, memory: int, cpus: float = 1.0):
        self.paths: list[Path] = []
        if os.geteuid() != 0:
            return
        settings = {"pids": {"pids.max": processes},
                    "memory": {"memory.limit_in_bytes": memory},
                    "cpu": {"cpu.cfs_period_us": self.PERIOD_US,
                            "cpu.cfs_quota_us": int(cpus * self.PERIOD_US)}}
        for controller, values in settings.items():
            base = CGROUPS / controller
            if not (base / "cgroup.procs").exists():
                continue
            path = base / f"z2r-{os.getpid()}-{id(self):x}"
            try:
                path.mkdir()
                for name, value in values.items():
                    (path / name).write_text(f"{value}\n")
            except OSError:
                with contextlib.suppress(OSError):
                    path.rmdir()
                continue
            self.paths.append(path)

    def enter(self) -> None:
        """Put the calling process (a child before exec) into each cgroup."""
        for path in self.paths:
            (path / "cgroup.procs").write_text(f"{os.getpid()}\n")

    def remove(self) -> None:
        """Kill whatever is still in the cgroups, then remove them (each must be empty)."""
        deadline = time.monotonic() + 5.0
        for path in self.paths:
            while time.monotonic() < deadline:
                try:
                    pids = (path / "cgroup.procs").read_text().split()
                except OSError:
                    pids = []
                for pid in pids:
                    with contextlib.suppress(OSError, ValueError):
                        os.kill(int(pid), signal.SIGKILL)
                try:
                    path.rmdir()
                    break
                except OSError:
                    time.sleep(0.02)
        self.paths = []
