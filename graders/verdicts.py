"""The verdict cache: a code exercise's verdict kept, so that nothing unchanged is regraded.

The verdict of a file is kept in the learner's state folder (`.z2r/verdicts/EX.json`, written
atomically) under the sha256 of the file's bytes and the graders' version (a hash of the
graders' and the reference's source, and of the libraries that decide a verdict). Only
derandomized profiles (learner, ci) are kept: their verdict is a function of that key. The
cache is the learner's own and self-reported: `grade-dir` and the Gradescope runner never read
it, they grade the file. `status`, `check`, `hint`, `run` and `watch` (graders/cli_learner.py,
graders/learner.py) and pytest (graders/pytest_plugin.py) read and fill it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from graders.metadata import CODE_ROOT, Exercise
from graders.metadata.files import RefusedFile, read_regular
from graders.predict.state import state_dir
from graders.results import COMPLETE_STATES, ExerciseResult
from reference.atomic import write_json_atomic

CACHE_SCHEMA = 1
CACHE_ENTRIES = 8          # verdicts kept per exercise (the learner's file, --impl files, undo)
CACHED_PROFILES = ("learner", "ci")   # derandomized: the same file always gets the same verdict
VERSION_LIBRARIES = ("torch", "hypothesis", "numpy")


@functools.cache
def grader_version() -> str:
    """A hash of everything but the learner's file that decides a verdict: the graders' and
    the reference's source (the checks compare with the reference) and the versions of the
    libraries that compute and draw the examples."""
    digest = hashlib.sha256()
    for base in ("graders", "reference"):
        for path in sorted((CODE_ROOT / base).rglob("*.py")):
            digest.update(path.relative_to(CODE_ROOT).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    digest.update(sys.version.encode())
    for name in VERSION_LIBRARIES:
        spec = importlib.util.find_spec(name)
        version = Path(spec.origin).with_name("version.py") if spec and spec.origin else None
        digest.update(name.encode() + (version.read_bytes() if version and version.is_file()
                                       else b"?"))
    return digest.hexdigest()


def _profile() -> str:
    return os.environ.get("HYPOTHESIS_PROFILE", "").strip() or "learner"


def file_digest(path: Path) -> str | None:
    """sha256 of the file's bytes, read once through the harness's one reader (None when it
    cannot be read: then nothing is cached for it)."""
    try:
        return hashlib.sha256(read_regular(path)).hexdigest()
    except RefusedFile:
        return None


def _key(exercise: Exercise, path: Path, digest: str, time_limit: float | None) -> dict:
    return {"file_sha256": digest, "path": str(Path(path).resolve()), "exercise": exercise.id,
            "graders": grader_version(), "profile": _profile(), "time_limit": time_limit}


def _cache_path(exercise_id: str) -> Path:
    return state_dir() / "verdicts" / f"{exercise_id}.json"


def _entries(exercise_id: str) -> list[dict]:
    try:
        data = json.loads(_cache_path(exercise_id).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return []  # none yet, or unreadable: graded again, never trusted half-read
    if not isinstance(data, dict) or data.get("schema") != CACHE_SCHEMA:
        return []
    entries = data.get("entries")
    return [e for e in entries if isinstance(e, dict) and isinstance(e.get("key"), dict)
            and isinstance(e.get("verdict"), dict)] if isinstance(entries, list) else []


def cached(exercise: Exercise, path: Path | None = None,
           time_limit: float | None = None) -> dict | None:
    """The verdict kept for this file's present bytes under the present graders, or None."""
    path = Path(path) if path is not None else exercise.path
    digest = file_digest(path)
    if digest is None or _profile() not in CACHED_PROFILES:
        return None
    key = _key(exercise, path, digest, time_limit)
    found = next((e["verdict"] for e in _entries(exercise.id) if e["key"] == key), None)
    if not (isinstance(found, dict) and found.get("state") in COMPLETE_STATES | {
            "not_attempted", "failing"}):
        return None
    return found


def slim(result: ExerciseResult) -> dict:
    """What the cache keeps of a result: what `status`, `run` and the next step read."""
    return {"state": result.state, "score": result.score, "max_score": result.max_score,
            "next_step": result.next_step, "summary": result.summary()}


def remember(exercise: Exercise, result: ExerciseResult, path: Path | None = None,
             time_limit: float | None = None, digest: str | None = None) -> None:
    """Keep the verdict of the file (as it was when graded: `digest`, taken before grading,
    must still be its hash, else the file changed meanwhile and nothing is kept). An error is
    never kept (the environment's trouble is tried again), nor a random profile's verdict.
    A state folder that cannot be written costs only the speed."""
    path = Path(path) if path is not None else exercise.path
    if result.state == "error" or _profile() not in CACHED_PROFILES:
        return
    now = file_digest(path)
    if now is None or (digest is not None and now != digest):
        return
    key = _key(exercise, path, now, time_limit)
    entries = [e for e in _entries(exercise.id) if e["key"] != key]
    entries.insert(0, {"key": key, "verdict": slim(result),
                       "time": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())})
    try:
        write_json_atomic(_cache_path(exercise.id), {"schema": CACHE_SCHEMA,
                                                     "entries": entries[:CACHE_ENTRIES]})
    except OSError:
        pass


def verdict(exercise: Exercise, grade: Callable[[], ExerciseResult],
            time_limit: float | None = None) -> tuple[dict, bool]:
    """(the verdict of the exercise's own file, whether it was kept from before): kept when
    the file and the graders are unchanged, else `grade()`d now and kept."""
    found = cached(exercise, None, time_limit)
    if found is not None:
        return found, True
    digest = file_digest(exercise.path)
    result = grade()
    remember(exercise, result, None, time_limit, digest)
    return slim(result), False
