"""The experiment behind a predict-then-run exercise: run the reference, or find a run to reuse.

A run is one `reference/diffusion.py --toy-only ...` invocation writing `DIR/metrics.json`.
When the graders launch it they also write `DIR/run.json` (start and finish times, the metrics'
SHA-256), so the start time is exact. A run the learner made by hand has only the metrics file;
its start is then estimated as the file's modification time minus the recorded wall time, which
leaves out the interpreter start-up (a second or two on the lenient side).

The instructor's tools (the draft sweep, the authoring check, the promotion gate's seeds) take
their runs from one store instead, `stored_runs`: the program is deterministic, so a finished
run of the same reference code with the same arguments is reused rather than made again. A
learner's check never uses the store: its run must start after the prediction.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import secrets
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from graders.predict.state import ROOT
from reference.atomic import write_json_atomic

OUTPUTS_ENV = "Z2R_EXERCISE_OUTPUTS"
STORE_ENV = "Z2R_RUN_STORE"
REFERENCE = ROOT / "reference" / "diffusion.py"
RUN_TIMEOUT_S = 300  # a toy run takes seconds; this only catches a hung process
# The numbers every predicate may rely on; a metrics file without them cannot settle anything.
REQUIRED_METRICS = (
    "toy_diffusion_mean_radius", "toy_diffusion_ring_hit", "toy_diffusion_modes_covered",
    "toy_regress_mean_radius", "toy_regress_ring_hit", "toy_regress_modes_covered",
    "toy_final_loss",
)


class RunProblem(Exception):
    """Why a run folder cannot settle a prediction. `kind` is one of: missing, corrupt,
    mismatch (other configuration or other reference code), stale (older than the
    prediction), failed (the reference exited with an error)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def outputs_dir(override: str | os.PathLike | None = None) -> Path:
    """`override`, else $Z2R_EXERCISE_OUTPUTS, else `outputs/exercises/` at the repo root."""
    if override is not None:
        return Path(override)
    return Path(os.environ.get(OUTPUTS_ENV) or ROOT / "outputs" / "exercises")


def shown_path(path: Path) -> str:
    """Relative to the repository when it is inside it: shorter to read and to paste."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def run_command(spec: dict, directory: Path, python: str | None = None) -> list[str]:
    return [python or sys.executable, str(REFERENCE), *spec["argv"], "--out", str(directory)]


def display_command(spec: dict, directory: Path) -> str:
    """The command as a learner would type it at the repository root."""
    python = ".venv/bin/python" if (ROOT / ".venv").exists() else "python"
    return " ".join([python, "reference/diffusion.py", *spec["argv"], "--out",
                     shown_path(directory)])


def reference_sha256() -> str:
    return hashlib.sha256(REFERENCE.read_bytes()).hexdigest()


@dataclasses.dataclass
class RunEvidence:
    """One finished run and what it measured."""
    name: str
    directory: Path
    metrics: dict
    metrics_sha256: str
    started_ns: int
    finished_ns: int
    source: str  # "graders" (launched by a check, run.json present) or "learner"
    code_sha256: str

    def record(self) -> dict:
        """What the learner state keeps about the run (enough to audit it later)."""
        return {"dir": shown_path(self.directory), "metrics_sha256": self.metrics_sha256,
                "started_ns": self.started_ns, "finished_ns": self.finished_ns,
                "source": self.source, "code_sha256": self.code_sha256,
                "wall_time_s": self.metrics["provenance"]["wall_time_s"]}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def read_run(name: str, spec: dict, directory: Path, code_sha256: str,
             command: str) -> RunEvidence:
    """The run in `directory`, checked for shape, configuration and code; else RunProblem."""
    path = directory / "metrics.json"
    try:
        raw = path.read_bytes()
        stat = path.stat()
    except FileNotFoundError:
        raise RunProblem("missing", f"no metrics at {shown_path(path)}; make them with:\n"
                                    f"  {command}") from None
    try:
        metrics = json.loads(raw.decode())
    except (ValueError, RecursionError) as err:  # not UTF-8, not JSON, too deep, a huge int
        raise RunProblem("corrupt", f"{shown_path(path)} is not valid JSON ({err}); make it "
                                    f"again with:\n  {command}") from None
    bad = [k for k in REQUIRED_METRICS if not _is_number(
        metrics.get(k) if isinstance(metrics, dict) else None)]
    provenance = metrics.get("provenance") if isinstance(metrics, dict) else None
    if not bad and not (isinstance(provenance, dict) and _is_number(provenance.get("wall_time_s"))
                        and isinstance(provenance.get("code_sha256"), str)):
        bad = ["provenance"]
    if bad:
        raise RunProblem("corrupt", f"{shown_path(path)} lacks {', '.join(bad)} (or they are not "
                                    f"numbers); make it again with:\n  {command}")
    config = metrics.get("config")
    wrong = {k: (config.get(k) if isinstance(config, dict) else None, v)
             for k, v in spec["config"].items()
             if not isinstance(config, dict) or config.get(k) != v}
    if wrong:
        what = ", ".join(f"{k}={got!r} (wanted {want!r})" for k, (got, want) in wrong.items())
        raise RunProblem("mismatch", f"{shown_path(path)} is not this exercise's configuration: "
                                     f"{what}; run:\n  {command}")
    if provenance["code_sha256"] != code_sha256:
        raise RunProblem("mismatch", f"{shown_path(path)} was made by another version of "
                                     f"reference/diffusion.py; run it again:\n  {command}")
    digest = hashlib.sha256(raw).hexdigest()
    wall_ns = int(provenance["wall_time_s"] * 1e9)
    started, source = stat.st_mtime_ns - wall_ns, "learner"
    record = _read_record(directory)
    if record and record.get("metrics_sha256") == digest:
        started, source = record["started_ns"], "graders"
    return RunEvidence(name, directory, metrics, digest, started, stat.st_mtime_ns, source,
                       code_sha256)


def _read_record(directory: Path) -> dict | None:
    """Our own run.json, if present and well-formed (anything else is ignored, not trusted)."""
    try:
        record = json.loads((directory / "run.json").read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if isinstance(record, dict) and isinstance(record.get("started_ns"), int) \
            and isinstance(record.get("metrics_sha256"), str):
        return record
    return None


def _wait_with_progress(procs: dict, specs: dict[str, dict], deadline: float,
                        stream: Any = None) -> None:
    """Wait for the runs, with one line saying what runs and for how long: rewritten in place
    on a terminal, printed every 10 s elsewhere (a log stays readable)."""
    stream = stream if stream is not None else sys.stderr
    tty = stream.isatty()
    names = ", ".join(f"{name} ({' '.join(specs[name]['argv'])})" for name in procs)
    start, shown = time.monotonic(), -10.0
    while any(p.poll() is None for p, _, _ in procs.values()) and time.monotonic() < deadline:
        elapsed = time.monotonic() - start
        if tty or elapsed - shown >= 10.0:
            running = sum(p.poll() is None for p, _, _ in procs.values())
            line = f"running {running} of {len(procs)}: {names} — {elapsed:.0f} s"
            stream.write(f"\r{line[:120]}\x1b[K" if tty else f"{line}\n")
            stream.flush()
            shown = elapsed
        time.sleep(0.2)
    if tty:
        stream.write(f"\rran {names} in {time.monotonic() - start:.0f} s\x1b[K\n")
        stream.flush()


def launch(specs: dict[str, dict], dirs: dict[str, Path],
           timeout_s: float = RUN_TIMEOUT_S) -> None:
    """Run the reference once per spec, all at once (they are independent, single-threaded
    processes), each logging to DIR/run.log; then write DIR/run.json. RunProblem on failure."""
    procs = {}
    for name, spec in specs.items():
        directory = dirs[name]
        directory.mkdir(parents=True, exist_ok=True)
        for stale in ("metrics.json", "run.json"):  # never let an old file pass for this run
            (directory / stale).unlink(missing_ok=True)
        log = open(directory / "run.log", "wb")  # closed after the process ends
        started = time.time_ns()
        proc = subprocess.Popen(run_command(spec, directory), cwd=ROOT, stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        procs[name] = (proc, log, started)
    deadline = time.monotonic() + timeout_s
    _wait_with_progress(procs, specs, deadline)
    failures = []
    for name, (proc, log, started) in procs.items():
        code = proc.poll()
        if code is None:  # past the deadline
            proc.kill()
            proc.wait()
        log.close()
        directory = dirs[name]
        command = display_command(specs[name], directory)
        if code != 0:
            tail = (directory / "run.log").read_text(errors="replace").strip().splitlines()[-5:]
            why = "timed out" if code is None else f"exited with status {code}"
            failures.append(f"the experiment {why}:\n  {command}\n  last output:\n    "
                            + "\n    ".join(tail or ["(none)"]))
            continue
        metrics_path = directory / "metrics.json"
        if not metrics_path.exists():
            failures.append(f"the experiment wrote no {shown_path(metrics_path)}:\n  {command}")
            continue
        write_json_atomic(directory / "run.json", sort_keys=True, data={
            "run_id": secrets.token_hex(8), "argv": specs[name]["argv"],
            "started_ns": started, "finished_ns": time.time_ns(),
            "metrics_sha256": hashlib.sha256(metrics_path.read_bytes()).hexdigest()})
    if failures:
        raise RunProblem("failed", "\n".join(failures))


# ---- the instructor's store of reference runs ------------------------------------------------
def store_dir() -> Path:
    """$Z2R_RUN_STORE, else `outputs/runs/` at the repo root."""
    return Path(os.environ.get(STORE_ENV) or ROOT / "outputs" / "runs")


def code_key(root: Path = ROOT) -> str:
    """What a stored run depends on besides its arguments: every source file of the reference
    package (the toy imports more than diffusion.py) and the torch release."""
    from importlib import metadata
    digest = hashlib.sha256()
    for path in sorted((root / "reference").rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    try:
        digest.update(metadata.version("torch").encode())
    except metadata.PackageNotFoundError:
        pass
    return digest.hexdigest()


def remove_abandoned(store: Path) -> list[str]:
    """Remove the temporary folders of runs whose process was killed before it could clean up
    (older than twice a run's time limit, so no live run's); their names."""
    cutoff = time.time() - 2 * RUN_TIMEOUT_S
    gone = []
    for temp in store.glob(".making-*") if store.is_dir() else ():
        try:
            if temp.stat().st_mtime < cutoff:
                shutil.rmtree(temp, ignore_errors=True)
                gone.append(temp.name)
        except FileNotFoundError:  # another process removed it first
            pass
    return gone


def stored_runs(specs: dict[str, dict], parallel: int | None = None) -> dict[str, RunEvidence]:
    """The finished reference run of each spec: from the store when one made by this code with
    these exact arguments is there and read_run accepts it, else run now (at most `parallel`
    processes at a time, one per core by default) and stored. RunProblem if a run fails.

    A run is made in a temporary folder and renamed into place whole, so a store folder is
    either complete or absent; two processes making the same run at once both succeed, and
    one of the two results is kept (they are the same numbers)."""
    parallel = max(1, parallel or min(2, os.cpu_count() or 1))
    store, key, code = store_dir(), code_key(), reference_sha256()
    remove_abandoned(store)
    dirs = {name: store / hashlib.sha256(json.dumps([key, spec["argv"]]).encode()).hexdigest()[:24]
            for name, spec in specs.items()}  # a folder per (code, arguments)

    def read(name: str) -> RunEvidence:
        spec = specs[name]
        return read_run(name, spec, dirs[name], code, display_command(spec, dirs[name]))

    found, missing = {}, []
    for name in specs:
        try:
            found[name] = read(name)
        except RunProblem:
            missing.append(name)
    for start in range(0, len(missing), parallel):
        chunk = missing[start:start + parallel]
        temps = {name: store / f".making-{dirs[name].name}-{secrets.token_hex(4)}"
                 for name in chunk}
        try:
            launch({name: specs[name] for name in chunk}, temps)
            for name in chunk:
                try:
                    os.rename(temps[name], dirs[name])
                except OSError:  # made meanwhile by another process, or an unusable leftover
                    try:
                        found[name] = read(name)
                        continue
                    except RunProblem:
                        shutil.rmtree(dirs[name], ignore_errors=True)
                        os.rename(temps[name], dirs[name])
                found[name] = read(name)
        finally:
            for temp in temps.values():
                shutil.rmtree(temp, ignore_errors=True)
    return {name: found[name] for name in specs}
