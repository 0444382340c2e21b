"""grade-dir's journal: one JSON line per graded submission, appended and fsynced the moment
the submission is graded, so that a run that is interrupted, killed or out of memory loses
nothing it finished, and `grade-dir --resume` grades only what the journal lacks.

The file (`NAME-journal.jsonl` beside `--json NAME.json`, or `--journal PATH`) is

    {"z2r_journal": 1, "course": {...}}            the header: what the results depend on
    {"submission": KEY, "results": [...]}          one per graded submission, in grading order
    {"complete": true}                             written when every submission was graded

KEY is the submission's results key (graders.results.result_key). `course` holds the
fingerprint of the harness code and exercise files, the exercises' ids, versions and points,
the class folder and the grading settings: a journal whose `course` differs from this run's is
refused, never mixed in. Only complete lines count: a write cut short by a crash leaves a last
line without its newline, which is ignored (and cut off before anything is appended).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from graders.metadata import Exercise
from graders.results import json_safe
from reference.atomic import write_bytes_atomic

VERSION = 1
# the signals grade-dir stops on: a record is never half-written because one arrived
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


class JournalError(Exception):
    """A journal that cannot be used as it is (grade-dir exits 2 with this message)."""


def course(root: Path, exercises: list[Exercise], directory: Path,
           settings: dict[str, Any]) -> dict[str, Any]:
    """What a submission's results depend on beside its own files: the harness's code (the
    graders, the exercise files, the reference program), the exercises, the class folder and
    the grading settings. Two runs with the same `course` grade a submission alike."""
    digest = hashlib.sha256()
    files = sorted({*root.glob("graders/**/*.py"), *root.glob("exercises/suggested/*.py"),
                    *root.glob("exercises/promoted/*.py"), root / "reference" / "diffusion.py"})
    for path in files:
        if path.is_file() and "__pycache__" not in path.parts:
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return json_safe({"code_sha256": digest.hexdigest(),
                      "exercises": [[e.id, e.meta.get("version", 1), e.points]
                                    for e in exercises],
                      "directory": str(directory), **settings})


def _differences(found: dict, wanted: dict) -> str:
    names = {"code_sha256": "the harness's code or exercise files", "exercises": "the exercises",
             "directory": "the class folder"}
    changed = [names.get(k, k) + ("" if k in names else f" ({found.get(k)!r} then, "
                                                           f"{wanted.get(k)!r} now)")
               for k in sorted(set(found) | set(wanted)) if found.get(k) != wanted.get(k)]
    return ", ".join(changed)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Delay the stop signals while a record is written: it reaches the disk whole, and the
    signal is handled right after."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _line(data: dict) -> bytes:
    return json.dumps(data, ensure_ascii=False, allow_nan=False).encode("utf-8") + b"\n"


class Journal:
    """An open journal, locked against a second grade-dir writing it at the same time."""

    def __init__(self, path: Path, handle: BinaryIO):
        self.path, self._file = path, handle

    @classmethod
    def _open(cls, path: Path) -> Journal:
        handle = open(path, "r+b")  # noqa: SIM115 (kept open for the run, closed by close())
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise JournalError(f"{path} is being written by another grade-dir run; wait for "
                               "it to end, or give this one another --journal") from None
        except OSError:  # a file system without locks (some network mounts): go on without
            pass
        return cls(path, handle)

    @classmethod
    def start(cls, path: Path, header: dict) -> Journal:
        """A new journal at `path` holding only `header`. An unfinished journal found there
        is refused (its results are the only copy of a killed run's work)."""
        if path.exists():
            state = read(path)
            if not state.complete:
                raise JournalError(
                    f"{path} holds an unfinished run ({len(state.records)} submission(s) "
                    "graded): add --resume to grade only the rest, or delete it (or give "
                    "another --journal) to grade everything again")
            cls._open(path).close()  # refused while another run still writes it
        write_bytes_atomic(path, _line({"z2r_journal": VERSION, "course": header}))
        folder = os.open(path.parent, os.O_RDONLY)
        try:  # the new file's name on disk too, not only its bytes
            os.fsync(folder)
        finally:
            os.close(folder)
        return cls._open(path)

    @classmethod
    def resume(cls, path: Path, header: dict) -> tuple[Journal, JournalState]:
        """The journal at `path`, opened to go on, and what it holds: refused when it was
        written for another course version, class folder or settings. A torn last line is
        cut off (it is the record a crash interrupted; that submission is graded again)."""
        journal = cls._open(path)
        try:
            state = read(path)
            found = state.header.get("course") or {}
            if found != header:
                raise JournalError(
                    f"{path} was written by a run that differs in {_differences(found, header)}; "
                    "its results would not be this run's: delete it (or give another "
                    "--journal) and run without --resume to grade everything again")
            journal._file.truncate(state.size)
            if state.complete:  # going on: the end marker moves to the new end
                journal._file.truncate(state.size - len(_line({"complete": True})))
            journal._sync()
        except BaseException:
            journal.close()
            raise
        return journal, state

    def append(self, key: str, results: list[dict]) -> None:
        """One graded submission, on disk when this returns."""
        self._write(_line({"submission": key, "results": json_safe(results)}))

    def finish(self) -> None:
        """Every submission is graded: a fresh run may replace this journal."""
        self._write(_line({"complete": True}))

    def _write(self, data: bytes) -> None:
        with _signals_held():
            self._file.seek(0, os.SEEK_END)
            self._file.write(data)
            self._sync()

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


@dataclasses.dataclass
class JournalState:
    """What a journal file holds: its header, the last record of each submission key, whether
    the run finished, its size up to the last whole line, and whether a torn line followed."""
    header: dict
    records: dict[str, list[dict]]
    complete: bool
    size: int
    torn: bool


def read(path: Path) -> JournalState:
    """Read a journal (JournalError when it is not one, or a line before the last is broken:
    that is no crash, but an edit)."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise JournalError(f"{path}: cannot be read ({err.strerror})") from None
    whole = data[:data.rfind(b"\n") + 1]
    lines = whole.split(b"\n")[:-1]
    header: Any = None
    records: dict[str, list[dict]] = {}
    complete = False
    for number, line in enumerate(lines, 1):
        try:
            entry = json.loads(line)
        except ValueError:
            entry = None
        if number == 1:
            if not (isinstance(entry, dict) and entry.get("z2r_journal") == VERSION
                    and isinstance(entry.get("course"), dict)):
                raise JournalError(f"{path} is not a grade-dir journal (version {VERSION}); "
                                   "give another --journal, or delete it")
            header = entry
        elif isinstance(entry, dict) and entry.get("complete") is True:
            complete = True
        elif isinstance(entry, dict) and isinstance(entry.get("submission"), str) and \
                isinstance(entry.get("results"), list) and \
                all(isinstance(r, dict) for r in entry["results"]):
            records[entry["submission"]] = entry["results"]
            complete = False
        else:
            raise JournalError(f"{path}, line {number}: not a journal record (was it edited?); "
                               "delete the line to grade that submission again")
    if header is None:  # the header itself was torn: nothing was graded yet
        raise JournalError(f"{path} is not a grade-dir journal (it has no header line); "
                           "delete it")
    return JournalState(header, records, complete, len(whole), len(whole) < len(data))
