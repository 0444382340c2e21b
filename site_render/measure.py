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

from site_render.project import (
    Chapter,
    WallclockRow,
    config_hash,
    read_wallclock,
    write_wallclock,
)


class MeasureError(Exception):
    pass


def _commit(chapter: Chapter) -> str:
    """Short commit id, with +dirty when the measured inputs differ from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=chapter.root,
                              capture_output=True, text=True, check=True).stdout.strip()
        paths = chapter.region_files + list(chapter.meta["code"]["run_inputs"])
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *paths], cwd=chapter.root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def measure(chapter: Chapter, tier: str, command: list[str] | None = None,
            timeout: float = 3600.0) -> WallclockRow:
    """Run the default reference run once, time it, write the row; MeasureError on failure
    (the CSV is then left as it was)."""
    tiers = [t["id"] for t in chapter.meta["wallclock"]["tiers"]]
    if tier not in tiers:
        raise MeasureError(f"unknown tier {tier!r}: chapter.toml [[wallclock.tiers]] lists "
                           f"{', '.join(tiers)}")
    read_wallclock(chapter)  # fail on a broken CSV before spending minutes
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
    row = WallclockRow(0, tier, shown, before, _commit(chapter),
                       datetime.datetime.now(datetime.UTC).date().isoformat(), "MEASURED")
    rows = read_wallclock(chapter)  # again: it may have been edited during the run
    kept = [r for r in rows if r.tier != tier]
    position = next((i for i, r in enumerate(rows) if r.tier == tier), len(kept))
    write_wallclock(chapter, kept[:position] + [row] + kept[position:])
    return row

