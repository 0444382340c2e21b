"""Drift checks (CI): the prose, the code regions, the ledger, the figures and the wall-clock
rows must agree. Every problem names a file and, where there is one, a line."""

from __future__ import annotations

import re
from pathlib import Path

from site_render import answers, claims, outcomes, prose
from site_render.exercises import load_exercises
from site_render.project import (
    STATUSES,
    Chapter,
    ChapterError,
    config_hash,
    figure_identity,
    load_chapter,
    load_figure,
    read_checktimes,
    read_ledger,
    read_wallclock,
)
from site_render.prose import Problem
from site_render.regions import Region, RegionError, read_regions

BLESS = "python -m site_render bless"


def _problem_from(err: Exception) -> Problem:
    if isinstance(err, RegionError):
        return Problem(err.path, err.line, err.message)
    text = str(err)
    match = re.match(r"([^:\s]+):(\d+): (.*)", text, re.S)
    if match:
        return Problem(match.group(1), int(match.group(2)), match.group(3))
    file, _, message = text.partition(": ")
    return Problem(file, 0, message)


def check_ledger(chapter: Chapter, regions: dict[str, list[Region]]) -> list[Problem]:
    ledger_rel = chapter.rel("ledger")
    try:
        ledger = read_ledger(chapter)
    except ChapterError as err:
        return [_problem_from(err)]
    problems = []
    for rel, found in regions.items():
        recorded = ledger.get(rel)
        if recorded is None:
            problems.append(Problem(ledger_rel, 0, f"{rel} is not in the ledger: review its "
                                    f"regions, then run `{BLESS}`"))
            continue
        for region in found:
            old = recorded.get(region.name)
            if old is None:
                problems.append(Problem(rel, region.start, (
                    f"region {region.name!r} is new (not in {ledger_rel}): review it, then run "
                    f"`{BLESS}`")))
            elif old != region.sha256:
                problems.append(Problem(rel, region.start, (
                    f"region {region.name!r} changed: recorded sha256 {old}, current "
                    f"{region.sha256}. Review the change (git diff {rel}), then run `{BLESS}`; "
                    f"regenerate the figures and re-measure the wall-clock rows that used it")))
        names = {r.name for r in found}
        for name in recorded:
            if name not in names:
                problems.append(Problem(ledger_rel, 0, (
                    f"region {name!r} of {rel} is recorded but no longer in the file: if that is "
                    f"intended, run `{BLESS}`")))
    for rel in ledger:
        if rel not in regions:
            problems.append(Problem(ledger_rel, 0, f"{rel} is recorded but not listed in "
                                    f"chapter.toml [code] regions: run `{BLESS}`"))
    return problems


def _identity_diff(chapter: Chapter, recorded: dict, current: dict) -> list[str]:
    diffs = []
    rec_regions, cur_regions = recorded.get("regions") or {}, current["regions"]
    for rel in sorted(set(rec_regions) | set(cur_regions)):
        old, new = rec_regions.get(rel, {}), cur_regions.get(rel, {})
        for name in list(new) + [n for n in old if n not in new]:
            if old.get(name) != new.get(name):
                diffs.append(f"region {rel}#{name}: recorded {str(old.get(name))[:12]}, "
                             f"current {str(new.get(name))[:12]}")
    rec_inputs, cur_inputs = recorded.get("inputs") or {}, current["inputs"]
    for rel in sorted(set(rec_inputs) | set(cur_inputs)):
        if rel not in cur_inputs:
            gone = not chapter.path(rel).exists()
            diffs.append(f"{rel}: {'deleted' if gone else 'recorded, no longer an input'}")
        elif rel not in rec_inputs:
            diffs.append(f"{rel}: new input")
        elif rec_inputs[rel] != cur_inputs[rel]:
            diffs.append(f"{rel}: changed")
    return diffs


def load_figures(chapter: Chapter) -> tuple[dict, list[Problem]]:
    """The figure files that can be read, and a problem for each one that cannot."""
    figures, problems = {}, []
    for name in chapter.figure_names:
        try:
            figures[name] = load_figure(chapter, name)
        except ChapterError as err:
            problems.append(_problem_from(err))
    return figures, problems


def check_figures(chapter: Chapter, regions: dict[str, list[Region]],
                  figures: dict) -> list[Problem]:
    """Each blessed figure file must come from the current code."""
    command = chapter.meta["figures"]["command"]
    problems = []
    for name, data in figures.items():
        rel = chapter.figure_rel(name)
        current = figure_identity(chapter, name, regions)
        provenance = data["provenance"]
        missing = [k for k in ("command", "seed", "versions", "regions", "inputs")
                   if k not in provenance]
        if missing:
            problems.append(Problem(rel, 0, f"provenance lacks {', '.join(missing)}: "
                                    f"re-run `{command}`"))
            continue
        diffs = _identity_diff(chapter, provenance, current)
        if diffs:
            more = f"; and {len(diffs) - 6} more" if len(diffs) > 6 else ""
            shown = "; ".join(diffs[:6]) + more
            problems.append(Problem(rel, 0, (
                f"produced by other code than the current one ({shown}): re-run `{command}` "
                "and review the new numbers in the page")))
    return problems


def check_wallclock(chapter: Chapter, regions: dict[str, list[Region]]) -> list[Problem]:
    rel = chapter.rel("wallclock")
    try:
        rows = read_wallclock(chapter)
    except ChapterError as err:
        return [_problem_from(err)]
    tiers = {t["id"] for t in chapter.meta["wallclock"]["tiers"]}
    measure = chapter.meta["wallclock"]["measure"]
    current = config_hash(chapter, regions)
    problems, seen = [], {}
    for row in rows:
        where = (rel, row.line)
        if row.tier not in tiers:
            problems.append(Problem(*where, f"unknown tier {row.tier!r} (chapter.toml "
                                    f"[[wallclock.tiers]]: {', '.join(sorted(tiers))})"))
        if row.tier in seen:
            problems.append(Problem(*where, f"tier {row.tier!r} again (first at line "
                                    f"{seen[row.tier]}): one row per tier"))
        seen.setdefault(row.tier, row.line)
        if row.status not in STATUSES:
            problems.append(Problem(*where, f"status {row.status!r}: must be MEASURED or PENDING"))
        elif row.status == "PENDING":
            if row.minutes or row.config_hash:
                problems.append(Problem(*where, "a PENDING row carries no minutes or config hash "
                                        "(a number without a measurement behind it)"))
        else:
            try:
                ok = float(row.minutes) > 0
            except ValueError:
                ok = False
            if not ok:
                problems.append(Problem(*where, f"minutes {row.minutes!r} is not a positive "
                                        "number"))
            if row.commit.endswith("+dirty"):
                problems.append(Problem(*where, (
                    f"tier {row.tier!r} was measured on a tree with uncommitted changes that the "
                    "row does not name: re-measure on a clean tree with "
                    f"`{measure} {row.tier}`")))
            if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", row.date):
                problems.append(Problem(*where, f"date {row.date!r} is not YYYY-MM-DD"))
            if row.config_hash != current:
                problems.append(Problem(*where, (
                    f"tier {row.tier!r} was measured with config hash {row.config_hash}, the "
                    f"current code gives {current}: re-measure with `{measure} {row.tier}`, or "
                    "set the row to PENDING (empty minutes, hash, commit, date)")))
    return problems


def declared_constants(meta: dict) -> set[str]:
    return {str(c.get("value")) for c in meta.get("constants", []) if isinstance(c, dict)}


def check_constants(chapter: Chapter) -> list[Problem]:
    """Each declared constant of the method must stand in the code that defines it: a number in
    the prose's math is then either that constant or refused."""
    rel = "chapter/chapter.toml"
    toml_lines = chapter.path(rel).read_text(encoding="utf-8").splitlines()
    problems = []
    for i, spec in enumerate(chapter.meta.get("constants", []), start=1):
        value = str(spec.get("value", "")) if isinstance(spec, dict) else ""
        line = next((n for n, text in enumerate(toml_lines, start=1)
                     if re.match(rf'\s*value\s*=\s*"{re.escape(value)}"', text)), 0)
        source, text = (spec.get("source"), spec.get("text")) if isinstance(spec, dict) else \
            (None, None)
        if not value or not isinstance(source, str) or not isinstance(text, str):
            problems.append(Problem(rel, line, f"[[constants]] entry {i}: needs value, source "
                                    "(a repo-relative file) and text (the code that defines it)"))
            continue
        if value not in text:
            problems.append(Problem(rel, line, f"constant {value}: its text {text!r} does not "
                                    "contain the value"))
            continue
        try:
            code = chapter.path(source).read_text(encoding="utf-8")
        except OSError:
            problems.append(Problem(rel, line, f"constant {value}: source {source} not found"))
            continue
        if not re.search(re.escape(text) + r"(?!\d)", code):  # 0.2 is not 0.25
            problems.append(Problem(rel, line, (
                f"constant {value}: {text!r} is no longer in {source}: the code changed the "
                "constant, so the math that quotes it is stale (update both)")))
    return problems


def check_prose(chapter: Chapter, regions: dict[str, list[Region]], broken: set[str],
                figures: dict, figures_complete: bool = True,
                predict_ids: list[str] | None = None) -> list[Problem]:
    """The prose's directives, numbers, claims and step words, and that it states no outcome
    of a predict-then-run exercise (`predict_ids`: None when unknown) before its question or
    outside a fold."""
    rel = chapter.rel("prose")
    try:
        text = chapter.path(rel).read_text(encoding="utf-8")
    except FileNotFoundError:
        return [Problem(rel, 0, "not found")]
    tokens = prose.make_markdown().parse(text)
    # None: the file's regions do not parse; that is reported once, not at every include.
    names = {f: None if f in broken else [r.name for r in regions[f]]
             for f in chapter.region_files}
    plain = set(chapter.meta.get("prose", {}).get("plain_numbers", []))
    meta = chapter.meta
    problems = prose.scan_prose(tokens, rel, figures, names, plain, declared_constants(meta))
    toml_text = chapter.path("chapter/chapter.toml").read_text(encoding="utf-8")
    problems += outcomes.check_outcomes(meta, tokens, rel, toml_text, predict_ids)
    if figures_complete:  # predicates over a missing figure file would only repeat that
        problems += claims.check_claims(meta, tokens, figures, rel, toml_text)
        steps = figures.get("ring", {}).get("config", {}).get("steps") or [None]
        problems += claims.check_step_words(tokens, figures, rel, max(steps) if steps[0] else
                                            None)
    texts = [(f"objective {i}", o.get("text", "")) for i, o in
             enumerate(meta.get("objectives", []), start=1)]
    texts += [(f"reading pointer {p.get('what', i)}", p.get("why", "")) for i, p in
              enumerate(meta.get("reading", {}).get("pointers", []), start=1)]
    for where, text in texts:
        problems += prose.scan_plain_text(text, "chapter/chapter.toml", where, plain)
    return problems


def _slug(text: str) -> str:  # as build.py names headings
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"


def check_anchors(chapter: Chapter, regions: dict[str, list[Region]],
                  exercises: list[str] | None) -> list[Problem]:
    """Links inside the page (`[ex1](#exercise-ex1)`) must point at something the page has:
    a heading, an exercise card, a code panel or the colophon."""
    rel = chapter.rel("prose")
    try:
        text = chapter.path(rel).read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    tokens = prose.make_markdown().parse(text)
    targets = {"colophon"}
    targets |= {f"exercise-{e}" for e in exercises or ()}
    targets |= {f"code-{r.name}" for found in regions.values() for r in found}
    items = list(prose.walk(tokens))
    for i, item in enumerate(items):
        if item.token.type == "heading_open" and i + 1 < len(items):
            targets.add(_slug(items[i + 1].token.content))
    problems = []
    for item in items:
        href = item.token.attrGet("href") if item.token.type == "link_open" else None
        if isinstance(href, str) and href.startswith("#") and href[1:] not in targets:
            problems.append(Problem(rel, item.line, (
                f"link {href} points at nothing on the page (anchors: headings, exercise-ID for "
                "the exercises' ids, code-REGION, colophon)")))
    return problems


def run_checks(root: Path | None = None) -> list[Problem]:
    try:
        chapter = load_chapter(root) if root else load_chapter()
    except ChapterError as err:
        return [_problem_from(err)]
    problems: list[Problem] = []
    regions: dict[str, list[Region]] = {}
    broken: set[str] = set()
    for rel in chapter.region_files:
        try:
            regions[rel] = read_regions(chapter.path(rel), rel)
        except RegionError as err:
            problems.append(_problem_from(err))
            broken.add(rel)
    figures, unreadable = load_figures(chapter)
    views, unreadable_exercises = load_exercises(chapter.root)  # read once for every check
    exercises = None if unreadable_exercises else [v.id for v in views]
    predicts = None if unreadable_exercises else [v.id for v in views if v.is_predict]
    if broken:  # fingerprints of a malformed file mean nothing; report the layout first
        return problems + check_prose(chapter, regions, broken, figures, predict_ids=predicts)
    problems += check_ledger(chapter, regions)
    problems += unreadable + check_figures(chapter, regions, figures)
    problems += check_wallclock(chapter, regions)
    problems += check_constants(chapter)
    try:
        read_checktimes(chapter)
    except ChapterError as err:
        problems.append(_problem_from(err))
    problems += answers.folds(chapter.meta, regions, exercises)[1]
    problems += check_prose(chapter, regions, broken, figures, not unreadable, predicts)
    problems += check_anchors(chapter, regions, exercises)
    return problems

