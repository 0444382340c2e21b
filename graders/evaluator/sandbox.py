"""The sandbox an evaluator child runs in: bubblewrap (Debian package `bubblewrap`), a host uid
without privilege, a system-call filter, and cgroups. This docstring is the one description of
the sandbox; the README and ARCHITECTURE.md point here.

What learner code gets, and why each piece is there:

- **Its own PID, mount, network, IPC, UTS and cgroup namespaces** (`--unshare-pid`, ...): it
  sees only its own processes, no network at all, no shared memory or semaphores of the host,
  and its own view of the file system.
- **An unprivileged uid on the host**, 65534 (nobody), with no capabilities and
  `no_new_privs`. A uid inside a user namespace is not the uid outside: bubblewrap started by
  root with `--unshare-user --uid 65534` runs the child as host *root* with an empty
  capability set, the owner of every root-owned file it can reach (`/proc/sys`, a stderr file
  handed to it). So when the grader is root, bubblewrap makes no user namespace: it sets the
  sandbox up as root and `setpriv` (util-linux) then drops the child to host uid/gid 65534,
  clears its supplementary groups, its bounding and inheritable capability sets, and sets
  `no_new_privs` before it executes the interpreter. `ps -o uid` of the child shows 65534.
  When the grader is not root, bubblewrap makes a user namespace whose 65534 maps to the
  grader's own uid (no host privilege to lose) and is told to let no further one be made.
- **A system-call filter** (`seccomp.py`, loaded by `--seccomp`): no keyrings (shared between
  sandboxes of one uid), no tracing, no new namespaces, no socket but AF_UNIX.
- **A read-only view**: the system libraries, the Python installation and venv, the evaluator's
  own folder (`child.py`, `wire.py`) and the reference package, plus a private scratch folder
  holding the one copy of what it grades. `/proc/sys` is bound read-only over the sandbox's
  own `/proc`, and the root of the sandbox is remounted read-only once it is laid out, so the
  only places it may write are a /tmp and a /dev/shm of TMP_SIZE each (world-writable with
  the sticky bit, since they are made by root). It does not see the harness tree, the class
  folder, other submissions, /sys or the grader's processes.
- **Nothing outlives its grader.** PID 1 of the sandbox's PID namespace is `init.py`, run by
  bubblewrap (`--as-pid-1`) as root before setpriv drops the uid, with a parent-death signal
  (`--die-with-parent`) that it keeps, since it never changes its credentials (a uid change
  clears that signal, so the learner's process never has one worth clearing). Learner code,
  as uid 65534, can neither signal nor trace it (and the filter refuses ptrace), whatever it
  does to its own signals. When the grader dies, even by SIGKILL, the init dies, and with it
  every process of the namespace. The init reaps everything the child leaves, so the CPU
  time of all the child ran reaches the grader's children's time, as a learner's check
  costs it; it keeps CAP_KILL to end what the child left once the child itself has ended.
- **Limits on the sandbox as a whole** (`Cgroups`): at most `processes` processes, `memory`
  bytes (its /tmp and /dev/shm included) and `cpus` cores, in cgroups nested inside the
  grader's own (so the grader's limits cover learner code too), cgroup v1 or v2. Per-process
  rlimits (address space, file size, no core dumps) bind in every case, and with no pids
  cgroup an RLIMIT_NPROC, which then counts all processes of uid 65534 together.
  `held()` says which of all these held for a given child.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from graders.evaluator import seccomp

NOBODY = 65534
SCRATCH = "/scratch"          # where the child's private folder appears inside the sandbox
EVALUATOR = "/z2r/evaluator"  # where graders/evaluator/ appears
LIBRARY = "/z2r/lib"          # where the importable library (the reference package) appears
TMP_SIZE = 64 << 20           # bytes of the sandbox's writable /tmp, and of its /dev/shm
INSTALL_HINT = "install bubblewrap (Debian/Ubuntu: apt-get install bubblewrap)"
SETPRIV_HINT = "install util-linux's setpriv (Debian/Ubuntu: apt-get install util-linux)"
CGROUP_PREFIX = "z2r-"        # the cgroups this module makes: z2r-<grader pid>-<n>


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


def _as_root() -> bool:
    return os.geteuid() == 0


def command(child_argv: list[str], scratch: Path, evaluator_dir: Path,
            library: dict[str, Path], seccomp_fd: int | None) -> list[str]:
    """bwrap's command line running `child_argv` inside the sandbox (paths in child_argv are
    the sandbox's: SCRATCH and EVALUATOR); `seccomp_fd` holds the filter (seccomp.pipe_with),
    passed on to bwrap."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        raise RuntimeError(f"the sandbox needs bwrap: {INSTALL_HINT}")
    argv = [bwrap, "--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts",
            "--unshare-cgroup", "--die-with-parent", "--new-session",
            "--clearenv", "--setenv", "HOME", SCRATCH, "--setenv", "PATH", "/usr/bin:/bin",
            "--setenv", "LANG", "C.UTF-8", "--setenv", "OMP_NUM_THREADS", "1",
            "--setenv", "PYTHONDONTWRITEBYTECODE", "1"]
    if _as_root():
        # no user namespace: setpriv, below, drops to host uid 65534. The init keeps only the
        # capabilities that dropping and ending the child's leftovers need; setpriv clears
        # them all for the child
        argv += ["--cap-drop", "ALL", "--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID",
                 "--cap-add", "CAP_SETPCAP", "--cap-add", "CAP_KILL"]
    else:
        argv += ["--unshare-user", "--uid", str(NOBODY), "--gid", str(NOBODY),
                 "--disable-userns", "--cap-drop", "ALL"]
    if seccomp_fd is not None:
        argv += ["--seccomp", str(seccomp_fd)]
    # /tmp first: a venv or a checkout under /tmp is then bound on top of it, not hidden by it
    argv += ["--perms", "1777", "--size", str(TMP_SIZE), "--tmpfs", "/tmp",
             "--proc", "/proc", "--ro-bind", "/proc/sys", "/proc/sys", "--dev", "/dev",
             # bwrap's /dev is a tmpfs sized by the machine's memory: the child gets a small
             # /dev/shm of its own, and the rest of /dev read-only
             "--perms", "1777", "--size", str(TMP_SIZE), "--tmpfs", "/dev/shm",
             "--remount-ro", "/dev"]
    binds = [(path, path) for path in _system_paths()]
    binds += [(str(scratch), SCRATCH),   # the copies, read-only, added as they come
              (str(evaluator_dir), EVALUATOR)]
    binds += [(str(path), f"{LIBRARY}/{name}") for name, path in sorted(library.items())]
    argv += _folders_above(dest for _, dest in binds)
    for source, dest in binds:
        argv += ["--ro-bind", source, dest]
    argv += ["--remount-ro", "/", "--chdir", SCRATCH, "--as-pid-1", "--",
             sys.executable, "-I", "-S", f"{EVALUATOR}/init.py"]
    if _as_root():
        argv += [_setpriv(), "--reuid", str(NOBODY), "--regid", str(NOBODY), "--clear-groups",
                 "--no-new-privs", "--bounding-set=-all", "--inh-caps=-all", "--"]
    return argv + child_argv


def _folders_above(paths) -> list[str]:
    """bwrap arguments making every folder above `paths` (0755): the ones bubblewrap makes on
    its own for a bind are 0700 when it runs as root, which uid 65534 could not pass."""
    argv: list[str] = []
    made: set[str] = set()
    for path in paths:
        for parent in reversed(Path(path).parents[:-1]):   # from the top, without "/"
            if str(parent) not in made:
                made.add(str(parent))
                argv += ["--perms", "0755", "--dir", str(parent)]
    return argv


def _setpriv() -> str:
    found = shutil.which("setpriv", path="/usr/bin:/bin")
    if found is None:
        raise RuntimeError(f"the sandbox, run as root, needs setpriv: {SETPRIV_HINT}")
    return found


@functools.cache
def unavailable() -> str:
    """'' when a sandbox can be made on this machine, else one line saying why not."""
    if shutil.which("bwrap") is None:
        return f"bubblewrap (bwrap) is not installed: {INSTALL_HINT}"
    if _as_root() and shutil.which("setpriv", path="/usr/bin:/bin") is None:
        return f"setpriv is not installed: {SETPRIV_HINT}"
    # The very command line grading uses (a probe with fewer flags once passed where the
    # real sandbox failed), running an interpreter that does nothing.
    with tempfile.TemporaryDirectory(prefix="z2r-probe-") as scratch:
        os.chmod(scratch, 0o755)
        filter_bytes = seccomp.program()
        fd = seccomp.pipe_with(filter_bytes) if filter_bytes else None
        try:
            probe = command([sys.executable, "-I", "-c", "pass"], Path(scratch),
                            Path(__file__).resolve().parent, {}, fd)
            return _run_probe(probe, () if fd is None else (fd,))
        finally:
            if fd is not None:
                os.close(fd)


def _run_probe(probe: list[str], fds: tuple[int, ...]) -> str:
    try:
        done = subprocess.run(probe, capture_output=True, timeout=60, stdin=subprocess.DEVNULL,
                              pass_fds=fds)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"bwrap could not start a sandbox ({err})"
    if done.returncode != 0:
        detail = done.stderr.decode("utf-8", "replace").strip().splitlines()
        needs = ("it needs to run as root, or unprivileged user namespaces"
                 if not _as_root() else "namespaces are refused here (a container?)")
        return ("bwrap is installed but cannot create a sandbox here"
                + (f" ({detail[-1]})" if detail else "") + f": {needs}")
    return ""


def held(*, sandboxed: bool, filtered: bool, cap: Cgroups | None, uid: int | None) -> str:
    """One line saying which parts of the isolation held for a child (for the reports)."""
    parts = []
    if sandboxed:
        parts.append("bubblewrap namespaces (own PID, mount, network, IPC, UTS, cgroup)")
        parts.append(f"host uid {NOBODY if _as_root() else os.geteuid()}, no capabilities, "
                     "no_new_privs")
    elif uid is not None:
        parts.append(f"no namespaces; host uid {uid}, no capabilities, no_new_privs")
    else:
        parts.append(f"no sandbox; runs as this user (uid {os.geteuid()})")
    if filtered:
        parts.append("seccomp filter (no keyrings, tracing, new namespaces or non-Unix sockets)")
    elif sandboxed or uid is not None:
        parts.append(f"no seccomp filter (no filter for the {platform.machine()} architecture)")
    parts.append(cap.describe() if cap is not None else "no cgroups; per-process limits only")
    return "; ".join(parts)


# ---- cgroups -----------------------------------------------------------------------------
def _mounts() -> list[tuple[str, str, str, list[str]]]:
    """(mount point, root inside the hierarchy, file system type, super options) of every
    cgroup file system this process sees, from /proc/self/mountinfo."""
    found = []
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/mountinfo").read_text().splitlines():
            left, _, right = line.partition(" - ")
            fields, tail = left.split(), right.split()
            if len(fields) >= 5 and len(tail) >= 3 and tail[0] in ("cgroup", "cgroup2"):
                found.append((fields[4], fields[3], tail[0], tail[2].split(",")))
    return found


def _own_cgroups() -> dict[str, str]:
    """This process's cgroup path per v1 controller, and under "" its cgroup v2 path."""
    own: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            _, controllers, path = line.split(":", 2)
            for name in controllers.split(",") if controllers else [""]:
                own[name] = path
    return own


def _below(mount: str, root: str, path: str) -> Path | None:
    """Where cgroup `path` (as /proc/self/cgroup names it) is, for a mount of `root`."""
    if path != root and not path.startswith(root.rstrip("/") + "/"):
        return None
    return Path(mount) / path[len(root):].lstrip("/")


class Cgroups:
    """Limits on everything one sandbox runs, together: at most `processes` processes,
    `memory` bytes (its /tmp and /dev/shm included) and `cpus` cores of CPU time, in a cgroup
    of its own nested in the grader's cgroup (cgroup v2, where the grader's cgroup lets it
    enable the controllers) or one per controller (cgroup v1's pids, memory and cpu). What
    cannot be made is skipped and said by `describe()`. Cgroups left by a grader that was
    killed are removed by the next one made beside them."""

    PERIOD_US = 100_000   # the CPU quota's period
    _made = itertools.count()

    def __init__(self, processes: int, memory: int, cpus: float = 1.0, *,
                 mounts: list[tuple[str, str, str, list[str]]] | None = None,
                 own: dict[str, str] | None = None):
        """`mounts` and `own` (what /proc/self/mountinfo and /proc/self/cgroup say, by
        default) let a test put the cgroups under a hierarchy it mounted itself."""
        self.paths: list[Path] = []
        self.version = 0
        self.limited: list[str] = []
        self.missing: list[str] = []
        name = f"{CGROUP_PREFIX}{os.getpid()}-{next(self._made)}"
        mounts = _mounts() if mounts is None else mounts
        own = _own_cgroups() if own is None else own
        v2 = [m for m in mounts if m[2] == "cgroup2"]
        v1 = [m for m in mounts if m[2] == "cgroup"]
        if v1 and any(c in m[3] for m in v1 for c in ("pids", "memory", "cpu")):
            self.version = 1
            self._make_v1(v1, own, name, processes, memory, cpus)
        elif v2 and "" in own:
            self.version = 2
            self._make_v2(v2[0], own[""], name, processes, memory, cpus)

    def _make_v1(self, mounts, own, name, processes, memory, cpus) -> None:
        settings = {"pids": {"pids.max": processes},
                    "memory": {"memory.limit_in_bytes": memory},
                    "cpu": {"cpu.cfs_period_us": self.PERIOD_US,
                            "cpu.cfs_quota_us": int(cpus * self.PERIOD_US)}}
        for controller, values in settings.items():
            mount = next((m for m in mounts if controller in m[3]), None)
            base = _below(mount[0], mount[1], own.get(controller, "/")) if mount else None
            if base is None or not self._make(base, name, values):
                self.missing.append(controller)
            else:
                self.limited.append(controller)

    def _make_v2(self, mount, own_path, name, processes, memory, cpus) -> None:
        base = _below(mount[0], mount[1], own_path)
        wanted = {"pids": {"pids.max": processes},
                  "memory": {"memory.max": memory, "memory.swap.max": 0},
                  "cpu": {"cpu.max": f"{int(cpus * self.PERIOD_US)} {self.PERIOD_US}"}}
        if base is None:
            self.missing = list(wanted)
            return
        enabled = set()
        for controller in wanted:   # the grader's cgroup must hand each one down
            with contextlib.suppress(OSError):
                (base / "cgroup.subtree_control").write_text(f"+{controller}\n")
            with contextlib.suppress(OSError):
                if controller in (base / "cgroup.subtree_control").read_text().split():
                    enabled.add(controller)
        values = {k: v for c in wanted if c in enabled for k, v in wanted[c].items()}
        if not self._make(base, name, values, tolerate={"memory.swap.max"}):
            self.missing = list(wanted)
            return
        self.limited = [c for c in wanted if c in enabled]
        self.missing = [c for c in wanted if c not in enabled]

    def _make(self, base: Path, name: str, values: dict, tolerate: set[str] = frozenset()
              ) -> bool:
        _remove_stale(base)
        path = base / name
        try:
            path.mkdir()
            for key, value in values.items():
                try:
                    (path / key).write_text(f"{value}\n")
                except OSError:
                    if key not in tolerate:
                        raise
        except OSError:
            with contextlib.suppress(OSError):
                path.rmdir()
            return False
        self.paths.append(path)
        return True

    def describe(self) -> str:
        if not self.version:
            return "no cgroups here; per-process limits only"
        held_ = ", ".join(self.limited) or "none"
        text = f"cgroup v{self.version} nested in the grader's: {held_}"
        if self.missing:
            text += f" (not held: {', '.join(self.missing)}; per-process limits only for those)"
        return text

    def enter(self) -> None:
        """Put the calling process (a child before exec) into each cgroup."""
        for path in self.paths:
            (path / "cgroup.procs").write_text(f"{os.getpid()}\n")

    def remove(self) -> None:
        """Kill whatever is still in the cgroups, then remove them (each must be empty)."""
        for path in self.paths:
            _kill_and_remove(path, time.monotonic() + 5.0)
        self.paths = []


def _kill_and_remove(path: Path, deadline: float) -> None:
    with contextlib.suppress(OSError):
        (path / "cgroup.kill").write_text("1\n")   # cgroup v2 (5.14+): the whole tree at once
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
            return
        except FileNotFoundError:
            return
        except OSError:
            time.sleep(0.02)


def _remove_stale(base: Path) -> None:
    """Remove the cgroups of graders that are gone (killed before they could remove them)."""
    with contextlib.suppress(OSError):
        for entry in base.iterdir():
            owner = entry.name[len(CGROUP_PREFIX):].split("-")[0]
            if not (entry.name.startswith(CGROUP_PREFIX) and owner.isdigit()):
                continue
            try:
                os.kill(int(owner), 0)
            except ProcessLookupError:
                _kill_and_remove(entry, time.monotonic() + 1.0)
            except OSError:
                pass
