"""`python -m site_render measure --tier ID`: time the default reference run on this machine
and record a MEASURED row for the tier in chapter/wallclock.csv (replacing that tier's row).

The run happens in a subprocess (this package never imports torch). The row's config hash
is `project.config_hash`: the run's command line plus the fingerprints of the code it ran,
so `check` can tell when a measurement no longer describes the current code."""

from __future__ import annotations

import datetime
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from site_render.exercises import exercise_ids
from site_render.project import (
    Chapter,
    WallclockRow,
    config_hash,
    read_wallclock,
    write_checktimes,
    write_wallclock,
)


class MeasureError(Exception):
    pass


def _git_state(chapter: Chapter) -> tuple[str, list[str]]:
    """(short HEAD, measured inputs that differ from it); ("unknown", []) outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=chapter.root,
                              capture_output=True, text=True, check=True).stdout.strip()
        paths = chapter.region_files + list(chapter.meta["code"]["run_inputs"])
        status = subprocess.run(["git", "status", "--porcelain", "--", *paths],
                                cwd=chapter.root, capture_output=True, text=True,
                                check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown", []
    dirty = sorted({line[3:].strip() for line in status.splitlines() if line.strip()})
    return head, dirty


def measure(chapter: Chapter, tier: str, command: list[str] | None = None,
            timeout: float = 3600.0, allow_dirty: bool = False) -> WallclockRow:
    """Run the default reference run once, time it, write the row; MeasureError on failure
    (the CSV is then left as it was). A tree whose measured inputs differ from HEAD is refused:
    the row's commit would not say what ran. `allow_dirty` records the differing files in the
    commit field instead (`HEAD+dirty:a;b`)."""
    tiers = [t["id"] for t in chapter.meta["wallclock"]["tiers"]]
    if tier not in tiers:
        raise MeasureError(f"unknown tier {tier!r}: chapter.toml [[wallclock.tiers]] lists "
                           f"{', '.join(tiers)}")
    read_wallclock(chapter)  # fail on a broken CSV before spending minutes
    head, dirty = _git_state(chapter)
    if dirty and not allow_dirty:
        raise MeasureError(f"the measured inputs differ from commit {head}: {', '.join(dirty)}. "
                           "Commit them first, so the row names the code that ran, or pass "
                           "--allow-dirty to record them in the row")
    commit = f"{head}+dirty:{';'.join(dirty)}" if dirty else head
    before = config_hash(chapter)
    argv = [sys.executable, *(command or chapter.meta["wallclock"]["command"])]
    with tempfile.TemporaryDirectory(prefix="z2r-measure-") as out:
        print(f"measuring tier {tier}: {' '.join(argv[1:])} --out {out}", file=sys.stderr)
        start = time.perf_counter()
        try:
            proc = subprocess.run([*argv, "--out", out], cwd=chapter.root, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise MeasureError(f"the run took longer than {timeout:.0f} s; nothing recorded"
                               ) from None
        seconds = time.perf_counter() - start
        if proc.returncode != 0:
            raise MeasureError(f"the run failed (exit {proc.returncode}); nothing recorded")
        try:
            json.loads((Path(out) / "metrics.json").read_text())
        except (OSError, ValueError):
            raise MeasureError("the run wrote no readable metrics.json; nothing recorded"
                               ) from None
    if config_hash(chapter) != before:
        raise MeasureError("the code changed during the run; measure again once edits are done")
    minutes = seconds / 60  # a tenth of a minute is plenty, but never round a run to zero
    shown = f"{minutes:.1f}" if minutes >= 1 else f"{minutes:.2g}"
    if _git_state(chapter) != (head, dirty):
        raise MeasureError("the tree changed during the run; measure again once edits are done")
    row = WallclockRow(0, tier, shown, before, commit,
                       datetime.datetime.now(datetime.UTC).date().isoformat(), "MEASURED")
    rows = read_wallclock(chapter)  # again: it may have been edited during the run
    kept = [r for r in rows if r.tier != tier]
    position = next((i for i, r in enumerate(rows) if r.tier == tier), len(kept))
    write_wallclock(chapter, kept[:position] + [row] + kept[position:])
    return row



# ---------------------------------------------------------------- learner check times
COPIED = ("exercises", "graders", "reference", "conftest.py", "pyproject.toml")


def _timed(argv: list[str], cwd: Path, timeout: float) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise MeasureError(f"{' '.join(argv[1:])} took longer than {timeout:.0f} s") from None
    return time.perf_counter() - start, proc


def measure_checks(chapter: Chapter, exercises: list[str] | None = None,
                   timeout: float = 600.0) -> list[dict[str, str]]:
    """Time `python -m graders check EX` as a learner who has done the work runs it: a code
    exercise graded on its reference solution (`--impl`), a predict-then-run exercise after a
    committed prediction (the check then runs the toy). Everything runs in a scratch copy, so
    the learner state of this tree is untouched. Writes chapter/checktime.csv."""
    import shutil

    order = exercises or exercise_ids(chapter.root) or []
    head, dirty = _git_state(chapter)
    commit = f"{head}+dirty:{';'.join(dirty)}" if dirty else head
    rows = []
    with tempfile.TemporaryDirectory(prefix="z2r-checktime-") as tmp:
        copy = Path(tmp) / "repo"
        copy.mkdir()
        for name in COPIED:
            source = chapter.root / name
            if source.is_dir():
                shutil.copytree(source, copy / name,
                                ignore=shutil.ignore_patterns("__pycache__", ".z2r"))
            elif source.is_file():
                shutil.copy(source, copy / name)
        for ex in order:
            solution = copy / "exercises" / "solutions" / ex / "solution.py"
            argv = [sys.executable, "-m", "graders", "check", ex]
            if solution.is_file():
                argv += ["--impl", str(solution)]
            else:  # predict-then-run: the check counts only after a prediction
                _, proc = _timed([sys.executable, "-m", "graders", "predict", ex, "A"], copy,
                                 timeout)
                if proc.returncode != 0:
                    raise MeasureError(f"graders predict {ex} A failed (exit {proc.returncode}):"
                                       f" {proc.stderr.strip()[-300:]}")
            print(f"timing graders {' '.join(argv[3:])}", file=sys.stderr)
            seconds, proc = _timed(argv, copy, timeout)
            if proc.returncode not in (0, 1):
                raise MeasureError(f"graders check {ex} could not run (exit {proc.returncode}):"
                                   f" {proc.stderr.strip()[-300:]}; nothing recorded")
            rows.append({"exercise": ex, "check_seconds": f"{seconds:.1f}", "commit": commit,
                         "date": datetime.datetime.now(datetime.UTC).date().isoformat()})
    write_checktimes(chapter, rows)
    return rows
