"""The promotion's move as one transaction: staged, checked, committed, or put back exactly.

A move is `git mv` plus the rewritten file (inside a git checkout), then the caller's check on
the staged tree, then one `git commit` of exactly those two paths. A journal
(`exercises/.promotion-journal.json`) holds the original bytes and index entry until then, so a
failure, Ctrl-C, SIGTERM or even a kill (recovered on the next run) leaves the tree as it was.
Other people's staged or unstaged changes are never touched. SIGINT/SIGTERM/SIGHUP are deferred
while the tree changes and acted on at the next safe point between two steps.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from reference.atomic import create_atomic, write_bytes_atomic

JOURNAL = "exercises/.promotion-journal.json"
TRAILER = "Z2R-Promotion"
GIT_TIMEOUT_S = 120.0


class PromoteError(Exception):
    """Bad usage or a broken environment (exit 2); the message says what to do."""


# ---- signals: deferred while the tree is changing --------------------------------------------
class _Signals:
    """While active, SIGINT/SIGTERM/SIGHUP are recorded, not acted on; `check()` raises
    KeyboardInterrupt at the next safe point (between steps, never inside a git command)."""

    NAMES = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self.pending: int | None = None
        self.saved: dict[int, Any] = {}
        self.shield = 0

    @contextlib.contextmanager
    def shielded(self) -> Iterator[None]:
        """No KeyboardInterrupt from check() inside (a git command, a rollback): the signal
        stays pending for the next safe point."""
        self.shield += 1
        try:
            yield
        finally:
            self.shield -= 1

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self.pending = None
        for name in self.NAMES:
            number = getattr(signal, name)
            self.saved[number] = signal.signal(number, self._record)
        try:
            yield
        finally:
            for number, handler in self.saved.items():
                signal.signal(number, handler)
            self.saved.clear()

    def _record(self, signum: int, frame: Any) -> None:
        self.pending = signum

    def check(self, where: str = "") -> None:
        if self.pending is not None and not self.shield:
            signum, self.pending = self.pending, None
            at = f" (at step {where!r})" if where else ""
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}{at}")


_signals = _Signals()


def _checkpoint(step: str) -> None:
    """The safe point after `step` of a move: a deferred signal stops the move here, and the
    put-back follows. (Tests replace this function to interrupt or kill a move at `step`.)"""
    _signals.check(step)


def run_interruptibly(cmd: list[str], *, cwd: Path, env: dict | None = None,
                      timeout: float) -> subprocess.CompletedProcess:
    """subprocess.run in its own session (a Ctrl-C reaches us, not it), polled so a deferred
    signal stops it at once; the child is killed on any way out. The result also carries
    `cpu_seconds`: the child's CPU time, every process it waited for included."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + timeout
        cpu = 0.0
        try:
            while proc.returncode is None:
                _signals.check()
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    proc.returncode = os.waitstatus_to_exitcode(status)
                    cpu = usage.ru_utime + usage.ru_stime
                    break
                if time.monotonic() > deadline:
                    raise subprocess.TimeoutExpired(cmd, timeout)
                time.sleep(0.02)
        finally:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        out.seek(0)
        err.seek(0)
        done = subprocess.CompletedProcess(cmd, proc.returncode,
                                           out.read().decode("utf-8", "replace"),
                                           err.read().decode("utf-8", "replace"))
        done.cpu_seconds = cpu  # type: ignore[attr-defined]
        return done


# ---- git ---------------------------------------------------------------------------------------
def _git(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "GIT_TERMINAL_PROMPT": "0"}
    with _signals.shielded():  # a git command killed half-way would leave index.lock behind
        for _attempt in range(20):
            proc = run_interruptibly(["git", *args], cwd=root, env=env, timeout=GIT_TIMEOUT_S)
            if proc.returncode == 0 or "index.lock" not in proc.stderr:
                break
            time.sleep(0.25)  # someone else's git is writing the index: wait, never remove it
    if check and proc.returncode != 0:
        raise PromoteError(f"git {' '.join(args)} failed: {proc.stderr.strip()}")
    return proc


def in_git_checkout(root: Path) -> bool:
    if shutil.which("git") is None:
        return False
    try:
        proc = _git(root, "rev-parse", "--show-toplevel", check=False)
    except OSError:
        return False
    return proc.returncode == 0 and Path(proc.stdout.strip()).resolve() == root.resolve()


def index_entry(root: Path, rel: str) -> str | None:
    """'mode,sha' of the path's index entry (None when untracked); refuses a conflicted one."""
    lines = _git(root, "ls-files", "-s", "--", rel).stdout.splitlines()
    if not lines:
        return None
    fields = lines[0].split("\t")[0].split()
    if len(lines) > 1 or fields[2] != "0":
        raise PromoteError(f"{rel} has merge conflicts in the git index: resolve them first")
    return f"{fields[0]},{fields[1]}"


def head(root: Path) -> str | None:
    proc = _git(root, "rev-parse", "-q", "--verify", "HEAD", check=False)
    return proc.stdout.strip() or None


# ---- the move and its journal ------------------------------------------------------------------
@dataclasses.dataclass
class Move:
    """One exercise file moving between folders, with what is needed to undo it exactly."""
    op: str                  # "promote" or "undo"
    exercise: str
    src: str                 # repo-relative
    dest: str
    src_b64: str             # the original bytes
    src_mode: int
    index: str | None        # the source's index entry before ("mode,sha"), None if untracked
    head: str | None
    made_dir: bool           # the destination folder did not exist
    git: bool
    pid: int = dataclasses.field(default_factory=os.getpid)

    @property
    def original(self) -> bytes:
        return base64.b64decode(self.src_b64)


def journal_path(root: Path) -> Path:
    return root / JOURNAL


def _write_journal(root: Path, move: Move) -> None:
    """Written whole to a temporary file, then linked into place: the link fails when a journal
    exists, so it is also the lock against a second promotion at the same time."""
    try:
        create_atomic(journal_path(root), json.dumps(dataclasses.asdict(move)).encode())
    except FileExistsError:
        raise PromoteError(f"{JOURNAL} appeared meanwhile: another promotion is running") from None


def _rollback(root: Path, move: Move) -> None:
    """Put the source back byte for byte, with its index entry, and remove the destination.
    The journal goes last: a rollback cut short is finished by the next run."""
    with _signals.shielded():
        src, dest = root / move.src, root / move.dest
        if not (src.is_file() and src.read_bytes() == move.original
                and src.stat().st_mode & 0o7777 == move.src_mode):
            write_bytes_atomic(src, move.original, move.src_mode)
        if dest.exists() or dest.is_symlink():
            dest.unlink()
        if move.made_dir and dest.parent.is_dir() and not any(dest.parent.iterdir()):
            dest.parent.rmdir()
        if move.git:
            _git(root, "update-index", "--force-remove", "--", move.dest)
            if move.index:
                _git(root, "update-index", "--add", "--cacheinfo", f"{move.index},{move.src}")
            else:
                _git(root, "update-index", "--force-remove", "--", move.src)
        journal_path(root).unlink(missing_ok=True)


def _committed(root: Path, move: Move) -> bool:
    """Whether a commit since the journal was written carries this move's trailer."""
    now = head(root)
    if not move.git or now is None or now == move.head:
        return False
    span = f"{move.head}..HEAD" if move.head else "HEAD"
    log = _git(root, "log", "--format=%B%x00", span, check=False).stdout
    return f"{TRAILER}: {move.op} {move.exercise}" in log


def recover(root: Path, say: Callable[[str], None]) -> None:
    """Finish or undo a move that was cut short (a killed process), from its journal."""
    path = journal_path(root)
    if not path.exists():
        return
    try:
        move = Move(**json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError) as err:
        raise PromoteError(f"{JOURNAL} is unreadable ({err}); inspect it, restore the "
                           "exercise file by hand, then delete it") from None
    with contextlib.suppress(ProcessLookupError, PermissionError):
        if move.pid != os.getpid():
            os.kill(move.pid, 0)
            raise PromoteError(f"another promotion (process {move.pid}) is running; wait for "
                               f"it (or, if that process is gone, delete {JOURNAL})")
    if _committed(root, move):
        path.unlink()
        say(f"An earlier {move.op} of {move.exercise} had completed (its commit is there); "
            f"removed its journal.")
        return
    _rollback(root, move)
    say(f"An earlier {move.op} of {move.exercise} was interrupted: {move.src} is back as it "
        f"was and {move.dest} is gone.")


def commit_message(move: Move, title: str, body: str) -> str:
    verb = "Promote" if move.op == "promote" else "Return to suggested:"
    return f"{verb} {move.exercise} ({title})\n\n{body}\n\n{TRAILER}: {move.op} {move.exercise}\n"


def apply_move(root: Path, move: Move, content: bytes, check: Callable[[], Any],
               message: str) -> tuple[Any, str | None]:
    """Stage the move, run `check` on the staged tree (it returns an evidence item), commit;
    on a failed check or any interruption, roll back. Returns (the item, the commit or None)."""
    src, dest = root / move.src, root / move.dest
    with _signals.deferred():
        _write_journal(root, move)  # outside the try: a journal that is not ours stays
        try:
            _checkpoint("journal")
            if move.made_dir:
                dest.parent.mkdir(parents=True)
            if move.git and move.index:
                _git(root, "mv", "--", move.src, move.dest)
            else:
                os.replace(src, dest)
            _checkpoint("moved")
            write_bytes_atomic(dest, content, move.src_mode)
            if move.git:
                _git(root, "add", "--", move.dest)
            _checkpoint("recorded")
            item = check()
            _checkpoint("checked")
            if not item.ok:
                _rollback(root, move)
                return item, None
            sha = None
            if move.git:
                _checkpoint("commit")
                paths = [move.src, move.dest] if move.index else [move.dest]
                with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
                    f.write(message)
                try:
                    _git(root, "commit", "-q", "-F", f.name, "--", *paths)
                finally:
                    os.unlink(f.name)
                sha = head(root)
            journal_path(root).unlink(missing_ok=True)
            return item, sha
        except BaseException:
            with _signals.shielded():
                if move.git and _committed(root, move):
                    journal_path(root).unlink(missing_ok=True)  # the commit is in: done
                else:
                    _rollback(root, move)
            raise
