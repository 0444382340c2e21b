"""The system-call filter every evaluator child runs under (a seccomp classic-BPF program).

Namespaces and an unprivileged uid already keep learner code from the host; this filter takes
away the few kernel interfaces that are shared *across* those walls, or that an unprivileged
process can use to make new ones, and that no graded function needs:

- keyrings (`add_key`, `request_key`, `keyctl`): the kernel's key store is keyed by uid, not by
  namespace, so a key one sandbox links in would be there for the next sandbox of that uid;
- tracing another process (`ptrace`, `process_vm_readv`/`writev`, `pidfd_getfd`): the bwrap
  processes around the child and copies of itself are the only ones it could reach;
- new namespaces (`unshare`, `setns`, `clone` with a CLONE_NEW* flag; `clone3`, whose flags a
  filter cannot read, answers ENOSYS so the C library falls back to `clone`): inside a user
  namespace of its own, a process holds every capability again;
- sockets of any family but AF_UNIX: the sandbox has no network, and without namespaces (the
  Gradescope fallback) this is what keeps the learner's uid off the container's network;
- `bpf`, `perf_event_open`, `userfaultfd`, `io_uring_*`: large kernel attack surfaces.

A refused call fails with an errno (EPERM, or EAFNOSUPPORT for a socket), so learner code
sees an ordinary error; a system call of another architecture's numbering (x32, i386 on
x86-64) ends the process. The filter is built here, by hand, from the kernel's documented
layout (linux/filter.h, linux/seccomp.h): bubblewrap loads it from a file descriptor
(`--seccomp FD`), and the unsandboxed fallback installs it itself with prctl.
"""

from __future__ import annotations

import ctypes
import errno
import functools
import os
import platform
import struct

# classic BPF opcodes (linux/filter.h)
_LD_ABS = 0x20     # BPF_LD | BPF_W | BPF_ABS: load 32 bits of seccomp_data at offset k
_JEQ = 0x15        # BPF_JMP | BPF_JEQ | BPF_K
_JGE = 0x35        # BPF_JMP | BPF_JGE | BPF_K
_JSET = 0x45       # BPF_JMP | BPF_JSET | BPF_K
_RET = 0x06        # BPF_RET | BPF_K
# seccomp return actions (linux/seccomp.h)
_ALLOW = 0x7FFF0000
_ERRNO = 0x00050000
_KILL_PROCESS = 0x80000000
# offsets in struct seccomp_data: nr, arch, instruction pointer, then six 64-bit arguments
_NR, _ARCH, _ARG0 = 0, 4, 16

AF_UNIX = 1
# CLONE_NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET, NEWTIME
_CLONE_NEW = 0x00020000 | 0x02000000 | 0x04000000 | 0x08000000 | 0x10000000 | 0x20000000 \
    | 0x40000000 | 0x00000080

# The numbers of the calls the filter looks at, per architecture (x86_64, aarch64), and each
# architecture's AUDIT_ARCH value with its column in that table.
_NUMBERS = {
    "socket": (41, 198), "clone": (56, 220), "ptrace": (101, 117), "add_key": (248, 217),
    "request_key": (249, 218), "keyctl": (250, 219), "unshare": (272, 97),
    "perf_event_open": (298, 241), "setns": (308, 268), "process_vm_readv": (310, 270),
    "process_vm_writev": (311, 271), "bpf": (321, 280), "userfaultfd": (323, 282),
    "io_uring_setup": (425, 425), "io_uring_enter": (426, 426), "io_uring_register": (427, 427),
    "clone3": (435, 435), "pidfd_getfd": (438, 438),
}
_ARCHES = {machine: (audit_arch, {name: pair[column] for name, pair in _NUMBERS.items()})
           for column, (machine, audit_arch) in enumerate((("x86_64", 0xC000003E),
                                                           ("aarch64", 0xC00000B7)))}
REFUSED = ("add_key", "request_key", "keyctl", "ptrace", "process_vm_readv",
           "process_vm_writev", "pidfd_getfd", "unshare", "setns", "bpf", "perf_event_open",
           "userfaultfd", "io_uring_setup", "io_uring_enter", "io_uring_register")
X32_BIT = 0x40000000


def _assemble(lines: list[tuple]) -> bytes:
    """struct sock_filter records from (op, k, jump-if-true, jump-if-false) tuples whose jumps
    name labels, and bare strings that set a label on the next instruction."""
    where: dict[str, int] = {}
    insns: list[tuple] = []
    for line in lines:
        if isinstance(line, str):
            where[line] = len(insns)
        else:
            insns.append(line)

    def hop(label: str | None, i: int) -> int:
        return 0 if label is None else where[label] - i - 1  # classic BPF jumps forward only

    return b"".join(struct.pack("=HBBI", op, hop(jt, i), hop(jf, i), k)
                    for i, (op, k, jt, jf) in enumerate(insns))


def program(machine: str | None = None) -> bytes | None:
    """The filter for `machine` (this one's by default) as struct sock_filter records, what
    bubblewrap's --seccomp reads; None for an architecture it does not know."""
    return _assembled(machine or platform.machine())


@functools.cache   # the same bytes for every sandbox a grader starts
def _assembled(machine: str) -> bytes | None:
    if machine not in _ARCHES:
        return None
    audit_arch, nr = _ARCHES[machine]
    lines: list[tuple | str] = [
        (_LD_ABS, _ARCH, None, None),
        (_JEQ, audit_arch, "native", None),
        (_RET, _KILL_PROCESS, None, None),        # another ABI's numbering: no filter fits it
        "native",
        (_LD_ABS, _NR, None, None)]
    if machine == "x86_64":                       # x32 calls are the same numbers | X32_BIT
        lines.append((_JGE, X32_BIT, "enosys", None))
    lines += [(_JEQ, nr[name], "eperm", None) for name in REFUSED]
    lines += [(_JEQ, nr["clone3"], "enosys", None),
              (_JEQ, nr["socket"], "socket", None),
              (_JEQ, nr["clone"], "clone", None),
              (_RET, _ALLOW, None, None),
              "socket", (_LD_ABS, _ARG0, None, None),     # the family (low 32 bits)
              (_JEQ, AF_UNIX, "allow", None),
              (_RET, _ERRNO | errno.EAFNOSUPPORT, None, None),
              "clone", (_LD_ABS, _ARG0, None, None),      # the flags (low 32 bits)
              (_JSET, _CLONE_NEW, "eperm", None),
              "allow", (_RET, _ALLOW, None, None),
              "eperm", (_RET, _ERRNO | errno.EPERM, None, None),
              "enosys", (_RET, _ERRNO | errno.ENOSYS, None, None)]
    return _assemble(lines)


def install(filter_bytes: bytes) -> None:
    """Load `filter_bytes` into the calling process (after fork, before exec: the unsandboxed
    fallback). Sets no_new_privs first, which an unprivileged process needs for a filter;
    raises OSError when the kernel refuses."""
    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_no_new_privs, pr_set_seccomp, seccomp_mode_filter = 38, 22, 2
    if libc.prctl(pr_set_no_new_privs, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")

    class SockFprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_char_p)]

    prog = SockFprog(len(filter_bytes) // 8, filter_bytes)
    if libc.prctl(pr_set_seccomp, seccomp_mode_filter, ctypes.byref(prog), 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_SECCOMP) failed")


def pipe_with(filter_bytes: bytes) -> int:
    """A readable fd holding `filter_bytes` and then end-of-file (for bwrap --seccomp FD)."""
    read, write = os.pipe()
    try:
        os.write(write, filter_bytes)  # a few hundred bytes: well within a pipe's buffer
    finally:
        os.close(write)
    return read
