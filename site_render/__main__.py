"""python -m site_render build [--out DIR] | check | bless | measure --tier ID | measure --checks

Exit codes: 0 fine, 1 drift or a failed step, 2 bad usage or unreadable chapter data."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from site_render.project import ROOT, ChapterError, load_chapter, root_problem
from site_render.regions import RegionError


def _build(args) -> int:
    from site_render.build import BuildError, build
    start = time.perf_counter()
    try:
        result = build(args.root, args.out)
    except BuildError as err:
        print(f"build failed:\n{err}", file=sys.stderr)
        return 1
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    note = (f" with {len(result.warnings)} drift warning(s), see the banner"
            if result.warnings else "")
    print(f"wrote {result.path} ({result.path.stat().st_size // 1024} KiB, "
          f"{time.perf_counter() - start:.2f} s){note}")
    return 0


def _check(args) -> int:
    from site_render.check import run_checks
    problems = run_checks(args.root)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"site_render check: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    print("site_render check: prose, regions, ledger, figures and wall-clock rows agree")
    return 0


def _bless(args) -> int:
    from site_render.project import current_regions, read_ledger, region_fingerprints, write_ledger
    chapter = load_chapter(args.root)
    try:
        current = region_fingerprints(current_regions(chapter))
    except RegionError as err:
        print(f"not blessed: {err}", file=sys.stderr)
        return 1
    try:
        old = read_ledger(chapter)
    except ChapterError:
        old = {}
    changes = []
    for rel, found in current.items():
        for name, sha in found.items():
            before = old.get(rel, {}).get(name)
            if before != sha:
                changes.append(f"  {rel}#{name}: {before[:10] if before else 'new'} -> {sha[:10]}")
        changes += [f"  {rel}#{name}: removed" for name in old.get(rel, {}) if name not in found]
    changes += [f"  {rel}: no longer tracked" for rel in old if rel not in current]
    if not changes:
        print(f"{chapter.rel('ledger')} already matches the code; nothing to bless")
        return 0
    write_ledger(chapter, current)
    print(f"blessed {chapter.rel('ledger')}:\n" + "\n".join(changes))
    print(f"next, if the code changed: `{chapter.meta['figures']['command']}` (figures), then "
          f"`{chapter.meta['wallclock']['measure']} TIER` for MEASURED rows; "
          "`python -m site_render check` says what is still stale")
    return 0


def _measure(args) -> int:
    from site_render.measure import MeasureError, measure, measure_checks
    chapter = load_chapter(args.root)
    if args.checks:
        try:
            rows = measure_checks(chapter, timeout=args.timeout)
        except MeasureError as err:
            print(f"measure --checks: {err}", file=sys.stderr)
            return 1
        for row in rows:
            print(f"chapter/checktime.csv: {row['exercise']} check {row['check_seconds']} s")
        return 0
    if not args.tier:
        parser_error = "measure needs --tier ID (the default run) or --checks (exercise checks)"
        print(f"error: {parser_error}", file=sys.stderr)
        return 2
    try:
        row = measure(chapter, args.tier, timeout=args.timeout, allow_dirty=args.allow_dirty)
    except MeasureError as err:
        print(f"measure: {err}", file=sys.stderr)
        return 1
    print(f"{chapter.rel('wallclock')}: {row.tier} = {row.minutes} min (MEASURED, config "
          f"{row.config_hash}, commit {row.commit}, {row.date})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m site_render", description=__doc__)
    parser.add_argument("--root", type=Path, default=ROOT, help=argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="write DIR/index.html (default build/site/)")
    build.add_argument("--out", type=Path, default=None, help="output folder")
    sub.add_parser("check", help="fail (exit 1) on any drift, naming file and line")
    sub.add_parser("bless", help="record the current region fingerprints after a review")
    measure = sub.add_parser("measure", help="time the default run, record a MEASURED row")
    measure.add_argument("--tier", help="a tier id from chapter/chapter.toml")
    measure.add_argument("--checks", action="store_true",
                         help="time each exercise's check instead (chapter/checktime.csv)")
    measure.add_argument("--timeout", type=float, default=3600.0, help="seconds (default 3600)")
    measure.add_argument("--allow-dirty", action="store_true",
                         help="measure uncommitted inputs, naming them in the row's commit")
    args = parser.parse_args(argv)
    problem = args.root == ROOT and root_problem(ROOT, "chapter/chapter.toml")
    if problem:  # no course checkout found here (an explicit --root is taken as given)
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.command == "build" and args.out is None:
        args.out = args.root / "build" / "site"
    handler = {"build": _build, "check": _check, "bless": _bless, "measure": _measure}
    try:
        return handler[args.command](args)
    except ChapterError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
