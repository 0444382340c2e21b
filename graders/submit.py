"""`python -m graders submit [--out FILE]`: the learner's hand-in, one zip.

It holds, laid out exactly as `grade-dir` and the Gradescope runner read a submission
(graders/instructor/intake.py): each code exercise's file at its place in the checkout
(`exercises/suggested/ex3_...py`), each predict-then-run record at `predictions/EX.json`
(from `.z2r/predictions/` when it is still there), the metrics of the runs that settled them
(`outputs/exercises/EX/RUN/metrics.json`, so the grader can compare the recorded hashes) and
the hint steps reached (`hints/EX.json`). Nothing is run; a broken record refuses the
hand-in with the reason (handed in, it would be graded as an error). The zip is written
atomically; the same files give the same bytes.
"""

from __future__ import annotations

import argparse
import io
import zipfile
from pathlib import Path

from graders.metadata import ROOT, Exercise, MetadataError, find_exercises

DEFAULT_OUT = Path("outputs") / "submission.zip"   # git-ignored: the zip is not part of the work
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


class SubmitError(Exception):
    """A hand-in that cannot be written (exit 2, nothing written)."""


def _regular(path: Path) -> bytes | None:
    """The file's bytes when it is a regular file reached through no symbolic link (the
    grader refuses a linked one, so the zip never carries one)."""
    if path.is_symlink() or not path.is_file():
        return None
    return path.read_bytes()


def hand_in(root: Path = ROOT) -> tuple[dict[str, bytes], list[str]]:
    """({path in the zip: bytes}, one line per exercise saying what goes in)."""
    from graders.predict.state import legacy_root, records_root
    try:
        exercises: list[Exercise] = find_exercises(root)
    except MetadataError as err:
        raise SubmitError(str(err)) from None
    files: dict[str, bytes] = {}
    lines = []
    for exercise in exercises:
        hint = _regular(records_root() / "hints" / f"{exercise.id}.json")
        old = legacy_root()
        if hint is None and old is not None:
            hint = _regular(old / "hints" / f"{exercise.id}.json")
        if hint is not None:
            files[f"hints/{exercise.id}.json"] = hint
        if exercise.kind != "predict":
            data = _regular(exercise.path)
            if data is None:
                lines.append(f"{exercise.id}: no {exercise.relpath(root)} to hand in (restore "
                             "it, or it is graded not attempted)")
                continue
            files[exercise.relpath(root)] = data
            lines.append(f"{exercise.id}: {exercise.relpath(root)}")
            continue
        lines.append(_prediction_files(exercise, files))
    return files, lines


def _prediction_files(exercise: Exercise, files: dict[str, bytes]) -> str:
    """A predict exercise's record and its runs' metrics, added to `files`; its line."""
    from graders.predict import counted_prediction
    from graders.predict.definition import ExerciseDefinitionError
    from graders.predict.exercise import load_exercise
    from graders.predict.runs import outputs_dir
    from graders.predict.state import PredictStateError, legacy_root, load_state, records_root
    try:
        state = load_state(exercise.id, records_root(), legacy_root())
        ex = load_exercise(exercise)
    except (PredictStateError, ExerciseDefinitionError, OSError) as err:
        raise SubmitError(f"{exercise.id}: {err}") from None
    if state is None:
        return f"{exercise.id}: no prediction yet (graded not attempted): {ex.predict_command()}"
    files[f"predictions/{exercise.id}.json"] = state.path.read_bytes() \
        if state.path.is_file() else _legacy_bytes(exercise.id)
    kept = []
    for name in ex.runs:
        metrics = _regular(outputs_dir() / exercise.id / name / "metrics.json")
        if metrics is not None:
            files[f"outputs/exercises/{exercise.id}/{name}/metrics.json"] = metrics
            kept.append(name)
    # settled: a check judged the prediction that counts (or the latest); a revision made
    # after an outcome was shown is recorded and does not unsettle it (as grading reads it)
    judged = {counted_prediction(state)["hash"], state.latest_prediction["hash"]}
    settled = any(c.get("prediction_hash") in judged for c in state.checks)
    return (f"{exercise.id}: predictions/{exercise.id}.json ("
            + ("settled by a check" if settled else
               f"not settled yet: run {ex.check_command()} first")
            + (f"; runs: {', '.join(kept)}" if kept else "; no run metrics") + ")")


def _legacy_bytes(exercise_id: str) -> bytes:
    from graders.predict.state import legacy_root, state_path
    legacy = legacy_root()
    if legacy is None:
        raise SubmitError(f"{exercise_id}: its prediction record vanished while being read")
    return state_path(exercise_id, legacy).read_bytes()


def zip_bytes(files: dict[str, bytes]) -> bytes:
    """The zip of `files`, in name order with a fixed date (the same files, the same bytes)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, files[name])
    return buffer.getvalue()


def submit_command(args: argparse.Namespace) -> int:
    """Write the hand-in zip; 0 written, 2 refused (nothing written)."""
    from graders.commands import CliError
    from reference.atomic import write_bytes_atomic
    root = Path(args.root or ROOT)
    out = Path(args.out) if args.out else root / DEFAULT_OUT
    if out.is_dir():
        raise CliError(f"--out {out} is a folder; name the zip file to write")
    try:
        files, lines = hand_in(root)
    except SubmitError as err:
        raise CliError(f"{err}\nNothing was written.") from None
    if not files:
        raise CliError("there is nothing to hand in: no exercise file and no prediction record")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(out, zip_bytes(files))
    except OSError as err:
        raise CliError(f"--out {out}: cannot write ({err})") from None
    print("\n".join(lines))
    print(f"wrote {out} ({len(files)} files): upload it as your submission. Handing in your "
          "repository instead? Commit predictions/ and hints/ with your exercise files.")
    return 0
