"""The learner's predict-then-run record: one JSON file per exercise, `predictions/EX.json` at
the repository root. That folder is committed with the learner's work (not git-ignored as
`.z2r/` is), so a repository hand-in carries the records; a record still at the old place,
`.z2r/predictions/EX.json`, is read when the new one is absent and moves on its next save.

Each file holds a random salt and a history of events (predictions and checks), oldest first.
Every event carries a salted SHA-256 over its content and the previous event's hash, so a
hand edit (a changed letter, a moved timestamp, a deleted entry) no longer verifies and is
reported instead of trusted. The salt sits in the same file, so this detects edits and
accidents; it cannot stop someone who recomputes the hashes.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import json
import os
import secrets
import shutil
import time
from pathlib import Path

from graders.metadata import ROOT  # the course checkout (decided there)
from reference.atomic import write_json_atomic

SCHEMA = 1
STATE_ENV = "Z2R_STATE_DIR"


class PredictStateError(Exception):
    """A state file that exists but cannot be trusted (the CLI exits 2 with this message)."""


def state_dir(override: str | os.PathLike | None = None) -> Path:
    """`override`, else $Z2R_STATE_DIR, else `.z2r/` at the repository root."""
    if override is not None:
        return Path(override)
    return Path(os.environ.get(STATE_ENV) or ROOT / ".z2r")


def records_root(override: str | os.PathLike | None = None) -> Path:
    """The folder holding `predictions/`: `override`, else $Z2R_STATE_DIR, else the
    repository root (committed, unlike `.z2r/`, which keeps only the hint steps)."""
    if override is not None:
        return Path(override)
    return Path(os.environ.get(STATE_ENV) or ROOT)


def legacy_root(override: str | os.PathLike | None = None) -> Path | None:
    """Where a record made before records were committed lies (`.z2r/`), when the default
    place is in use; None for an explicit folder (a test's, intake's copy)."""
    if override is not None or os.environ.get(STATE_ENV):
        return None
    return ROOT / ".z2r"


def state_path(exercise_id: str, directory: Path) -> Path:
    return directory / "predictions" / f"{exercise_id}.json"


def utc_text(time_ns: int) -> str:
    """A timestamp a person can read (UTC, whole seconds)."""
    moment = dt.datetime.fromtimestamp(time_ns / 1e9, tz=dt.UTC)
    return moment.strftime("%Y-%m-%d %H:%M:%S UTC")


def _event_hash(salt: str, exercise_id: str, prev: str, event: dict) -> str:
    body = {k: v for k, v in event.items() if k != "hash"}
    text = json.dumps({"salt": salt, "exercise": exercise_id, "prev": prev, "event": body},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclasses.dataclass
class PredictionState:
    exercise: str
    path: Path
    salt: str = dataclasses.field(default_factory=lambda: secrets.token_hex(16))
    history: list[dict] = dataclasses.field(default_factory=list)

    @property
    def predictions(self) -> list[dict]:
        return [e for e in self.history if e["type"] == "prediction"]

    @property
    def checks(self) -> list[dict]:
        return [e for e in self.history if e["type"] == "check"]

    @property
    def latest_prediction(self) -> dict | None:
        found = self.predictions
        return found[-1] if found else None

    def _append(self, event: dict) -> dict:
        prev = self.history[-1]["hash"] if self.history else ""
        event = dict(event)
        event["hash"] = _event_hash(self.salt, self.exercise, prev, event)
        self.history.append(event)
        return event

    def add_prediction(self, choice: str, now_ns: int | None = None) -> dict:
        now_ns = time.time_ns() if now_ns is None else now_ns
        return self._append({"type": "prediction", "choice": choice, "time_ns": now_ns,
                             "time": utc_text(now_ns)})

    def add_check(self, record: dict, now_ns: int | None = None) -> dict:
        now_ns = time.time_ns() if now_ns is None else now_ns
        return self._append({"type": "check", "time_ns": now_ns, "time": utc_text(now_ns),
                             **record})

    def to_json(self) -> dict:
        return {"schema": SCHEMA, "exercise": self.exercise, "salt": self.salt,
                "history": self.history}


def _backup(path: Path, raw: bytes) -> Path:
    """Keep a copy of a broken file, named by its content so repeats don't pile up copies."""
    backup = path.with_name(f"{path.name}.broken-{hashlib.sha256(raw).hexdigest()[:12]}")
    if not backup.exists():
        shutil.copy2(path, backup)
    return backup


def _broken(path: Path, raw: bytes, reason: str) -> PredictStateError:
    backup = _backup(path, raw)
    return PredictStateError(
        f"{path} is not a valid prediction record: {reason}.\n"
        f"It was left as it is, and a copy was saved as {backup}.\n"
        f"Restore the file, or delete it to start this exercise over "
        f"(its earlier predictions are then lost).")


def _check_event(event: object, index: int) -> str | None:
    """What is wrong with one history entry, or None."""
    if not isinstance(event, dict):
        return f"history entry {index} is not an object"
    kind = event.get("type")
    if kind not in ("prediction", "check"):
        return f"history entry {index} has an unknown type {kind!r}"
    if not isinstance(event.get("time_ns"), int) or not isinstance(event.get("hash"), str):
        return f"history entry {index} lacks a time_ns or hash"
    if kind == "prediction" and not isinstance(event.get("choice"), str):
        return f"history entry {index} (a prediction) has no choice"
    return None


def load_state(exercise_id: str, directory: Path,
               legacy: Path | None = None) -> PredictionState | None:
    """The exercise's record, None if there is none yet; PredictStateError if it is broken.
    With `legacy`, a record found only there is read, and saved to `directory` next time."""
    path = state_path(exercise_id, directory)
    target = path
    if legacy is not None and not os.path.lexists(path) \
            and os.path.lexists(state_path(exercise_id, legacy)):
        path = state_path(exercise_id, legacy)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as err:
        raise PredictStateError(f"cannot read {path}: {err}") from err
    try:
        data = json.loads(raw.decode())
    except (ValueError, RecursionError) as err:  # not UTF-8, not JSON, too deep, a huge int
        raise _broken(path, raw, f"it is not JSON ({err})") from err
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise _broken(path, raw, f"it is not a schema-{SCHEMA} record")
    if data.get("exercise") != exercise_id:
        raise _broken(path, raw, f"it belongs to {data.get('exercise')!r}, not {exercise_id}")
    salt, history = data.get("salt"), data.get("history")
    if not isinstance(salt, str) or not salt or not isinstance(history, list):
        raise _broken(path, raw, "its salt or history is missing")
    prev = ""
    for i, event in enumerate(history):
        problem = _check_event(event, i)
        if problem:
            raise _broken(path, raw, problem)
        if event["hash"] != _event_hash(salt, exercise_id, prev, event):
            raise _broken(path, raw, f"history entry {i} does not match its hash "
                                     "(the file was edited by hand)")
        prev = event["hash"]
    return PredictionState(exercise_id, target, salt, history)


def new_state(exercise_id: str, directory: Path) -> PredictionState:
    return PredictionState(exercise_id, state_path(exercise_id, directory))


def save_state(state: PredictionState) -> None:
    """Atomic write: an interrupted save leaves the previous file intact."""
    write_json_atomic(state.path, state.to_json(), sort_keys=True)
