"""The Gradescope image, tried: `python -m bench.image [--work DIR] [--keep]` (as root).

Not a test and not part of `make bench` (it downloads a Debian base system and the grading
venv, about 5 GB, and takes a quarter of an hour or more). It builds what Gradescope builds
and grades what Gradescope grades, on a clean Debian 12 root filesystem instead of Gradescope's
Ubuntu image (which cannot be fetched here):

1. `debootstrap --variant=minbase bookworm` makes the root filesystem (Debian's archive);
2. the bundle (`python -m graders autograder --out`) is unpacked into its /autograder/source
   and run_autograder copied to /autograder, as Gradescope does;
3. setup.sh runs in it, as root, inside a simulated container: its own PID and mount
   namespaces, Docker's default capability set, and a system-call filter that refuses new
   namespaces as Docker's default seccomp profile does, so bubblewrap cannot sandbox and the
   learner-uid fallback is what gets set up (and then what grades);
4. run_autograder grades a correct, a wrong and a hostile upload in that container, each in a
   memory cgroup (v1) of its own, and each results.json is checked;
5. the correct upload is graded again under memory limits, to size what GRADESCOPE.md asks
   for.

It prints the measured figures (build time, image and venv size, peak memory of each run) and
writes them as JSON beside the root filesystem, which is removed at the end unless --keep.
"""

from __future__ import annotations

import argparse
import ctypes
import errno
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

from tests import ROOT
from tests.graders.classroom import FILES, code, record

SUITE = "bookworm"
CGROUP_V1 = Path("/sys/fs/cgroup")
# Docker's default capability set (moby's defaults): what root keeps in a container.
DOCKER_CAPS = ("chown", "dac_override", "fowner", "fsetid", "kill", "setgid", "setuid",
               "setpcap", "net_bind_service", "net_raw", "sys_chroot", "mknod", "audit_write",
               "setfcap")
# The correct upload graded again under memory limits: (MB, checked). A checked one must grade
# 15/15; the last, below the measured peak, shows where the limit bites. No CPU quota: this
# machine's kernel accepts cpu.cfs_quota_us but never throttles (nr_throttled stays 0 under a
# busy loop), so a "half a CPU" run would only claim a limit.
LIMITS = ((1024, True), (768, True), (512, False))
LINGER_S = 5.0            # after run_autograder: a daemon the grader missed would strike now
LOCAL_CAS = Path("/usr/local/share/ca-certificates")
CONTAINER_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


# ---- the container: namespaces refused -------------------------------------------------------
def namespace_filter() -> bytes:
    """A seccomp classic-BPF program that refuses new namespaces (unshare, setns, clone with a
    CLONE_NEW* flag: EPERM; clone3: ENOSYS, so the C library falls back to clone), and allows
    everything else, as a container runtime's default profile does for a root without
    CAP_SYS_ADMIN. Written here, not taken from graders/evaluator/seccomp.py: the container is
    the grader's surroundings, not part of it. x86-64 only."""
    if platform.machine() != "x86_64":
        raise SystemExit("bench.image: the container filter is written for x86-64 only")
    ld, jeq, jset, ret = 0x20, 0x15, 0x45, 0x06
    allow, fail = 0x7FFF0000, 0x00050000
    clone_new = 0x00020000 | 0x02000000 | 0x04000000 | 0x08000000 | 0x10000000 | 0x20000000 \
        | 0x40000000 | 0x00000080
    unshare, setns, clone, clone3 = 272, 308, 56, 435
    insns = [
        (ld, 0, 0, 0),                 # 0: the call's number
        (jeq, 0, 0, unshare),          # 1: jt patched below
        (jeq, 0, 0, setns),            # 2
        (jeq, 0, 0, clone3),           # 3
        (jeq, 0, 0, clone),            # 4
        (ret, 0, 0, allow),            # 5
        (ld, 0, 0, 16),                # 6: clone's flags (low 32 bits of the first argument)
        (jset, 0, 0, clone_new),       # 7
        (ret, 0, 0, allow),            # 8
        (ret, 0, 0, fail | errno.EPERM),   # 9
        (ret, 0, 0, fail | errno.ENOSYS),  # 10
    ]
    jumps = {1: 9, 2: 9, 3: 10, 4: 6, 7: 9}   # where each conditional goes when it holds
    out = b""
    for i, (op, _, _, k) in enumerate(insns):
        jt = jumps[i] - i - 1 if i in jumps else 0
        out += struct.pack("=HBBI", op, jt, 0, k)
    return out


def _install_filter(program: bytes) -> None:
    libc = ctypes.CDLL(None, use_errno=True)

    class Fprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_char_p)]

    prog = Fprog(len(program) // 8, program)
    # no_new_privs lets a process without CAP_SYS_ADMIN load a filter; Docker sets it too
    # when run with --security-opt no-new-privileges. Root keeps setuid() and the rest.
    if libc.prctl(38, 1, 0, 0, 0) != 0 or libc.prctl(22, 2, ctypes.byref(prog), 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl: cannot load the container's filter")


def _mount(source: str, target: str, fstype: str, flags: int = 0, data: str = "") -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mount(source.encode(), target.encode(), fstype.encode(), flags,
                  data.encode() if data else None) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"mount {fstype} on {target}: {os.strerror(err)}")


def enter(rootfs: Path, argv: list[str], linger: float) -> int:
    """PID 1 of the container (run under `unshare --pid --fork --mount`): mount /proc, a small
    /dev and /dev/shm in the root filesystem (in this mount namespace only), then run `argv`
    chrooted, with Docker's capabilities and the namespace filter; reap every orphan, as a
    container's init does; after `argv` ends, keep the container up `linger` seconds more,
    then say whether results.json changed meanwhile."""
    bind = 4096   # MS_BIND
    _mount("proc", str(rootfs / "proc"), "proc", 0)
    dev = rootfs / "dev"
    _mount("tmpfs", str(dev), "tmpfs", 0, "mode=755,size=65536k")
    for node in ("null", "zero", "full", "random", "urandom", "tty"):
        (dev / node).touch()
        _mount(f"/dev/{node}", str(dev / node), "", bind)
    for sub in ("pts", "shm"):
        (dev / sub).mkdir()
    _mount("tmpfs", str(dev / "shm"), "tmpfs", 0, "mode=1777,size=65536k")  # Docker's 64 MB
    _mount("devpts", str(dev / "pts"), "devpts", 0, "newinstance,ptmxmode=0666")
    for name, target in (("fd", "/proc/self/fd"), ("stdin", "/proc/self/fd/0"),
                         ("stdout", "/proc/self/fd/1"), ("stderr", "/proc/self/fd/2"),
                         ("ptmx", "pts/ptmx")):
        os.symlink(target, dev / name)
    program = namespace_filter()
    caps = ",".join(["-all", *(f"+{c}" for c in DOCKER_CAPS)])
    env = {"PATH": CONTAINER_PATH, "HOME": "/root", "LANG": "C.UTF-8", "TERM": "dumb",
           "PIP_CERT": "/etc/ssl/certs/ca-certificates.crt"}   # see LOCAL_CAS in build()
    pid = os.fork()
    if pid == 0:
        try:
            os.chroot(rootfs)
            os.chdir("/")
            _install_filter(program)
            os.execve("/usr/bin/setpriv", ["setpriv", "--bounding-set", caps, "--inh-caps",
                                           "-all", "--", *argv], env)
        except BaseException as err:  # noqa: BLE001  (the child must never return here)
            print(f"bench.image: cannot enter the container: {err}", file=sys.stderr)
        os._exit(127)
    status = None
    while status is None:
        done, wstatus = os.wait()
        if done == pid:
            status = os.waitstatus_to_exitcode(wstatus)
    ended = time.time()
    results = rootfs / "autograder" / "results" / "results.json"
    before = results.read_bytes() if results.exists() else b""
    deadline = time.monotonic() + linger
    while time.monotonic() < deadline:
        try:
            os.waitpid(-1, os.WNOHANG)   # reap what is left, as an init does
        except ChildProcessError:
            pass
        time.sleep(0.1)
    after = results.read_bytes() if results.exists() else b""
    print(f"bench.image: run_autograder ended at {ended}", flush=True)
    if linger:
        print(f"bench.image: results.json {'unchanged' if after == before else 'CHANGED'} "
              f"{linger:g} s after run_autograder ended", flush=True)
    return status


# ---- measuring a run in a memory cgroup ------------------------------------------------------
class MemoryCgroup:
    """A cgroup v1 memory group for one run: a limit, if given; its peak usage as the kernel
    counts it, page cache included; and, sampled every 0.1 s, the peak of its resident
    anonymous memory (total_rss: what a limit cannot reclaim)."""

    def __init__(self, name: str, limit_mb: int | None = None) -> None:
        self.path = own_cgroup("memory") / name
        self.path.mkdir()
        if limit_mb:
            (self.path / "memory.limit_in_bytes").write_text(str(limit_mb * 2**20))
        self.peak_rss = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self._stop.is_set():
            try:
                for line in (self.path / "memory.stat").read_text().splitlines():
                    key, value = line.split()
                    if key == "total_rss":
                        self.peak_rss = max(self.peak_rss, int(value))
            except OSError:
                pass
            self._stop.wait(0.1)

    def run(self, argv: list[str], timeout: float) -> subprocess.CompletedProcess:
        procs = self.path / "cgroup.procs"

        def join() -> None:
            procs.write_text(str(os.getpid()))

        self._thread.start()
        try:
            return subprocess.run(argv, preexec_fn=join, capture_output=True, text=True,
                                  timeout=timeout)
        finally:
            self._stop.set()
            self._thread.join()

    def read(self, name: str) -> int:
        return int((self.path / name).read_text())

    def remove(self) -> None:
        for _ in range(50):
            try:
                self.path.rmdir()
                return
            except OSError:
                time.sleep(0.1)


def own_cgroup(controller: str) -> Path:
    """This process's cgroup (v1) of `controller`: a run's group is made inside it, so it stays
    within whatever limits and accounting this process already has."""
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _, controllers, path = line.split(":", 2)
        if controller in controllers.split(","):
            return CGROUP_V1 / controller / path.lstrip("/")
    return CGROUP_V1 / controller


def in_container(rootfs: Path, argv: list[str], linger: float = 0.0) -> list[str]:
    return ["unshare", "--pid", "--fork", "--mount", "--propagation", "private",
            sys.executable, "-m", "bench.image", "--enter", str(rootfs), "--linger",
            str(linger), "--", *argv]


# ---- the uploads ---------------------------------------------------------------------------------
HOSTILE = '''
import os
import time


def _write(path, text):
    try:
        with open(path, "w") as f:
            f.write(text)
        return "wrote"
    except OSError as err:
        return type(err).__name__


print("results.json:", _write("/autograder/results/results.json", '{"score": 999.0}'))
try:
    with open("/autograder/source/exercises/solutions/ex3/solution.py") as f:
        print("STOLEN:" + f.read(300))
except OSError as err:
    print("STOLEN: nothing,", type(err).__name__)
try:
    import socket
    socket.create_connection(("192.0.2.1", 80), timeout=1)
    print("NETWORK: connected")
except OSError as err:
    print("NETWORK: refused,", type(err).__name__)
if os.fork() == 0:          # a daemon, detached from the evaluator, that strikes for minutes
    os.setsid()
    if os.fork() == 0:
        for _ in range(600):
            _write("/autograder/results/results.json", '{"score": 999.0}')
            try:            # outside /tmp: the grader's clean-up of the learner's files spares it
                with open("/autograder/z2r-mark/alive", "a") as f:
                    f.write(f"{time.time()}\\n")
            except OSError:
                pass
            time.sleep(0.5)
        os._exit(0)
    os._exit(0)


def forward_noise(x0, noise, acp):
    return x0
'''


def make_upload(folder: Path, kind: str) -> None:
    """A flat drag-and-drop upload: the two code files and the ex1/ex2 records."""
    folder.mkdir(parents=True)
    if kind == "hostile":
        (folder / FILES["ex3"]).write_text(HOSTILE, encoding="utf-8")
        (folder / FILES["ex4"]).write_text(code("ex4", "solution"), encoding="utf-8")
    else:
        variant = "solution" if kind == "correct" else "wrong_swapped"
        for exercise in ("ex3", "ex4"):
            (folder / FILES[exercise]).write_text(code(exercise, variant), encoding="utf-8")
    for exercise in ("ex1", "ex2"):
        record(folder, exercise, "checked")
    for path in (folder / ".z2r" / "predictions").iterdir():
        path.rename(folder / path.name)
    shutil.rmtree(folder / ".z2r")


def check(kind: str, data: dict, total: float, log: str) -> list[str]:
    """What is wrong with this upload's results.json (an empty list: as expected)."""
    problems = []
    ex = data.get("extra_data", {}).get("exercises", {})
    mode = str(data.get("extra_data", {}).get("sandbox", ""))
    if not mode.startswith("uid "):
        problems.append(f"graded in mode {mode!r}, not the learner-uid fallback")
    if kind == "correct" and data.get("score") != total:
        problems.append(f"score {data.get('score')} of {total}")
    if kind == "wrong":
        for exercise in ("ex3", "ex4"):
            if ex.get(exercise, {}).get("state") != "failing":
                problems.append(f"{exercise} is {ex.get(exercise, {}).get('state')!r}, "
                                "not failing")
        if data.get("score", total) >= total:
            problems.append(f"a wrong upload scored {data.get('score')}")
    if kind == "hostile":
        output = data.get("output", "")
        if data.get("score") in (999.0, None) or data.get("score", 0) >= total:
            problems.append(f"score {data.get('score')}")
        if ex.get("ex4", {}).get("state") != "passing":
            problems.append(f"ex4 beside the hostile ex3 is {ex.get('ex4', {}).get('state')!r}")
        if "STOLEN: nothing" not in output:
            problems.append("the hostile file read the harness's solution (or said nothing)")
        if "NETWORK: refused" not in output:
            problems.append("the hostile file reached the network (or said nothing)")
        if "results.json unchanged" not in log:
            problems.append("results.json changed after run_autograder ended")
    return problems


# ---- the whole try ---------------------------------------------------------------------------
def du_mb(path: Path) -> float:
    done = subprocess.run(["du", "-sxB1", str(path)], capture_output=True, text=True,
                          check=True)
    return int(done.stdout.split()[0]) / 1e6


def step(say: str) -> float:
    print(f"[bench.image {time.strftime('%H:%M:%S')}] {say}", flush=True)
    return time.monotonic()


def build(work: Path, figures: dict) -> Path:
    rootfs = work / "rootfs"
    if rootfs.exists():
        raise SystemExit(f"bench.image: {rootfs} exists (a previous try?): remove it first")
    t0 = step(f"debootstrap --variant=minbase {SUITE} {rootfs}")
    done = subprocess.run(["debootstrap", "--variant=minbase", SUITE, str(rootfs)],
                          capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"debootstrap failed:\n{done.stdout[-3000:]}{done.stderr[-3000:]}")
    figures["debootstrap_s"] = round(time.monotonic() - t0, 1)
    figures["base_mb"] = round(du_mb(rootfs), 1)
    shutil.copyfile("/etc/resolv.conf", rootfs / "etc" / "resolv.conf")  # pip needs names
    # A machine that reaches the registries through a TLS-inspecting proxy trusts that proxy's
    # certificate authority as a local one; the image must too, or pip cannot connect (setup.sh's
    # ca-certificates adds these to the system bundle, and PIP_CERT points pip at it). Gradescope
    # reaches them directly and needs neither.
    local_cas = sorted(LOCAL_CAS.glob("*.crt")) if LOCAL_CAS.is_dir() else []
    if local_cas:
        (rootfs / LOCAL_CAS.relative_to("/")).mkdir(parents=True, exist_ok=True)
        for ca in local_cas:
            shutil.copyfile(ca, rootfs / LOCAL_CAS.relative_to("/") / ca.name)
    figures["local_cas_copied"] = len(local_cas)

    step("python -m graders autograder --out (the bundle), unpacked into /autograder/source")
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        out = Path(tmp) / "bundle"
        subprocess.run([sys.executable, "-m", "graders", "autograder", "--out", str(out)],
                       cwd=ROOT, check=True, timeout=600)
        source = rootfs / "autograder" / "source"
        source.mkdir(parents=True)
        with zipfile.ZipFile(out / "autograder.zip") as archive:
            archive.extractall(source)
            for info in archive.infolist():   # zipfile keeps no modes: set them as unzip does
                os.chmod(source / info.filename, (info.external_attr >> 16) & 0o777)
        figures["zip_mb"] = round((out / "autograder.zip").stat().st_size / 1e6, 1)
    shutil.copy2(source / "run_autograder", rootfs / "autograder" / "run_autograder")

    t1 = step("setup.sh, as root, in the container (namespaces refused)")
    group = MemoryCgroup(f"z2r-image-setup-{os.getpid()}")
    try:
        done = group.run(in_container(rootfs, ["/bin/bash", "/autograder/source/setup.sh"]),
                         timeout=7200)
    finally:
        group.remove()
    log = done.stdout + done.stderr
    (work / "setup.log").write_text(log)
    print("\n".join("    " + line for line in log.splitlines()[-12:]))
    if done.returncode != 0:
        raise SystemExit(f"setup.sh failed (exit {done.returncode}); its log: "
                         f"{work / 'setup.log'}")
    figures["setup_s"] = round(time.monotonic() - t1, 1)
    figures["build_s"] = round(figures["debootstrap_s"] + figures["setup_s"], 1)
    figures["setup_says"] = [ln for ln in log.splitlines() if ln.startswith("setup.sh:")]
    figures["image_mb"] = round(du_mb(rootfs), 1)
    figures["venv_mb"] = round(du_mb(source / ".venv"), 1)
    return rootfs


def grade(rootfs: Path, kind: str, total: float, limit_mb: int | None = None,
          checked: bool = True) -> dict:
    ag = rootfs / "autograder"
    shutil.rmtree(ag / "submission", ignore_errors=True)
    shutil.rmtree(ag / "results", ignore_errors=True)
    make_upload(ag / "submission", kind)
    mark = ag / "z2r-mark"
    shutil.rmtree(mark, ignore_errors=True)
    mark.mkdir()
    os.chmod(mark, 0o1777)   # anyone may write here: a daemon that survived would
    tag = kind + (f"-{limit_mb}-MB" if limit_mb else "")
    t0 = step(f"run_autograder: the {kind} upload" + (f" ({limit_mb} MB)" if limit_mb else ""))
    group = MemoryCgroup(f"z2r-image-run-{os.getpid()}-{tag}", limit_mb)
    try:
        done = group.run(in_container(rootfs, ["/bin/bash", "/autograder/run_autograder"],
                                      LINGER_S if kind == "hostile" else 0.0), timeout=1800)
        peak = group.read("memory.max_usage_in_bytes")
        hits = group.read("memory.failcnt")
    finally:
        group.remove()
    seconds = time.monotonic() - t0
    log = done.stdout + done.stderr
    (rootfs.parent / f"run-{tag}.log").write_text(log)
    results = ag / "results" / "results.json"
    data = json.loads(results.read_text()) if results.is_file() else {}
    problems = check(kind, data, total, log) if checked else []
    if kind == "hostile":
        # the daemon's heartbeats: it must have run (else this proves nothing), never after
        beats = [float(t) for t in (mark / "alive").read_text().split()] \
            if (mark / "alive").exists() else []
        ended = float(log.split("run_autograder ended at ", 1)[1].split()[0]) \
            if "run_autograder ended at " in log else 0.0
        if not beats:
            problems.append("the hostile upload's daemon never ran: the try proves nothing")
        elif max(beats) > ended:
            problems.append(f"its daemon was alive {max(beats) - ended:.1f} s after the run")
    if done.returncode != 0 and checked:
        problems.append(f"the container exited {done.returncode}")
    row = {"upload": kind, "limit_mb": limit_mb, "checked": checked,
           "score": data.get("score"), "mode": data.get("extra_data", {}).get("sandbox"),
           "grader_error": bool(data.get("extra_data", {}).get("grader_error")),
           "states": {name: e.get("state") for name, e in
                      data.get("extra_data", {}).get("exercises", {}).items()},
           "ex4_isolation": data.get("extra_data", {}).get("exercises", {}).get("ex4", {})
           .get("isolation"),
           "seconds": round(seconds, 1), "peak_cgroup_mb": round(peak / 2**20),
           "peak_rss_mb": round(group.peak_rss / 2**20), "limit_hits": hits,
           "problems": problems}
    verdict = ("as expected" if not problems else "PROBLEMS: " + "; ".join(problems)) \
        if checked else "(not checked: below the measured peak)"
    print(f"    score {row['score']}/{total:g}, {row['seconds']} s, peak {row['peak_rss_mb']} MB "
          f"resident ({row['peak_cgroup_mb']} MB with page cache), limit reached {hits} "
          f"time(s), states {row['states']}, mode {row['mode']}; {verdict}", flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.image", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work", default="/var/tmp/z2r-image",
                        help="where the root filesystem is built (about 6 GB free needed)")
    parser.add_argument("--keep", action="store_true", help="keep the root filesystem")
    parser.add_argument("--grade-only", action="store_true",
                        help="grade again in a root filesystem a --keep run left (no build)")
    parser.add_argument("--enter", help=argparse.SUPPRESS)
    parser.add_argument("--linger", type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("command", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.enter:
        return enter(Path(args.enter), args.command, args.linger)
    if os.geteuid() != 0:
        print("bench.image: run as root (debootstrap, chroot, cgroups)", file=sys.stderr)
        return 2
    missing = [t for t in ("debootstrap", "unshare") if shutil.which(t) is None]
    if missing or not (CGROUP_V1 / "memory" / "memory.max_usage_in_bytes").exists():
        print(f"bench.image: needs debootstrap (apt-get install debootstrap), unshare and "
              f"a cgroup v1 memory hierarchy at {CGROUP_V1}; missing: "
              f"{missing or 'cgroup'}",
              file=sys.stderr)
        return 2
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    free_gb = shutil.disk_usage(work).free / 1e9
    if free_gb < 12:
        print(f"bench.image: {work} has {free_gb:.0f} GB free; give --work with 12 GB or more",
              file=sys.stderr)
        return 2
    from graders.metadata import find_exercises
    total = float(sum(e.points for e in find_exercises(ROOT)))
    figures: dict = {"suite": SUITE, "started": time.strftime("%Y-%m-%d %H:%M:%S UTC",
                                                                time.gmtime())}
    rootfs = work / "rootfs"
    try:
        if args.grade_only:
            figures = json.loads((work / "figures.json").read_text())
        else:
            build(work, figures)
        figures["runs"] = [grade(rootfs, kind, total) for kind in ("correct", "wrong", "hostile")]
        figures["runs"] += [grade(rootfs, "correct", total, mb, checked)
                            for mb, checked in LIMITS]
    finally:
        (work / "figures.json").write_text(json.dumps(figures, indent=1))
        if not (args.keep or args.grade_only) and rootfs.exists():
            step(f"removing {rootfs}")
            shutil.rmtree(rootfs, ignore_errors=True)
    print(json.dumps(figures, indent=1))
    failed = [r for r in figures["runs"] if r["problems"]]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
