"""The chapter as data: chapter.toml, the fingerprint ledger, figure JSON, the wall-clock CSV,
and the hashes that tie figures and measurements to the code that produced them."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import importlib.util
import io
import json
import sys
import tomllib
from pathlib import Path

from reference.atomic import write_text_atomic
from site_render.regions import Region, read_regions

CHAPTER_TOML = "chapter/chapter.toml"


def load_metadata(root: Path, name: str):
    """The package graders/metadata/ under `root` (pure stdlib), loaded from its folder under
    the module name `name`: `import graders` is not needed for it, so neither graders'
    __init__ nor torch is loaded. Its modules import each other relatively, which resolves
    inside `name`."""
    folder = Path(root) / "graders" / "metadata"
    spec = importlib.util.spec_from_file_location(
        name, folder / "__init__.py", submodule_search_locations=[str(folder)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file runs
    try:
        spec.loader.exec_module(module)
    except BaseException:
        for loaded in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
            sys.modules.pop(loaded, None)
        raise
    return module


# graders/metadata/ beside this package: the one place the course root is decided
_FINDER = load_metadata(Path(__file__).resolve().parents[1], "_site_render_root_finder")
ROOT = _FINDER.ROOT
root_problem = _FINDER.root_problem
WALLCLOCK_FIELDS = ["tier", "minutes", "config_hash", "commit", "date", "status"]
STATUSES = ("MEASURED", "PENDING")


class ChapterError(ValueError):
    """Unreadable or inconsistent chapter data, located at a file (and line, when known)."""


def sha256_file(path: Path) -> str:
    # CRLF read as LF, as for regions: a checkout with autocrlf must not look like a change.
    return hashlib.sha256(path.read_bytes().replace(b"\r\n", b"\n")).hexdigest()


@dataclasses.dataclass
class Chapter:
    root: Path
    meta: dict

    def path(self, rel: str) -> Path:
        return self.root / rel

    def rel(self, key: str) -> str:
        """Repo-relative path of one of chapter.toml's [files] entries."""
        return f"chapter/{self.meta['files'][key]}"

    @property
    def region_files(self) -> list[str]:
        return list(self.meta["code"]["regions"])

    @property
    def figure_names(self) -> list[str]:
        return list(self.meta["figures"]["files"])

    def figure_rel(self, name: str) -> str:
        return f"chapter/{self.meta['figures']['files'][name]}"


def load_chapter(root: Path = ROOT) -> Chapter:
    path = root / CHAPTER_TOML
    try:
        meta = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ChapterError(f"{CHAPTER_TOML}: not found under {root}") from None
    except tomllib.TOMLDecodeError as err:
        raise ChapterError(f"{CHAPTER_TOML}: {err}") from None
    required = {"files": ("prose", "ledger", "wallclock"),
                "code": ("regions", "run_inputs"),
                "figures": ("command", "files", "inputs"),
                "wallclock": ("command", "measure", "tiers"),
                "reading": ("repo", "commit", "pointers")}
    for section, keys in required.items():
        for key in keys:
            if key not in meta.get(section, {}):
                raise ChapterError(f"{CHAPTER_TOML}: missing [{section}] {key}")
    return Chapter(root, meta)


def current_regions(chapter: Chapter) -> dict[str, list[Region]]:
    """Regions of every file the page includes from; RegionError on a malformed file."""
    return {rel: read_regions(chapter.path(rel), rel) for rel in chapter.region_files}


def region_fingerprints(regions: dict[str, list[Region]]) -> dict[str, dict[str, str]]:
    return {rel: {r.name: r.sha256 for r in found} for rel, found in regions.items()}


def hash_inputs(chapter: Chapter, patterns: list[str]) -> dict[str, str]:
    """sha256 of every file matching the glob patterns, by repo-relative path (sorted)."""
    out: dict[str, str] = {}
    for pattern in patterns:
        for file in sorted(chapter.root.glob(pattern)):
            if file.is_file():
                out[file.relative_to(chapter.root).as_posix()] = sha256_file(file)
    return dict(sorted(out.items()))


def code_identity(chapter: Chapter, patterns: list[str],
                  regions: dict[str, list[Region]] | None = None) -> dict:
    """What a result depends on: the region fingerprints plus whole-file hashes of the files
    matching `patterns`. A mismatch with what a result recorded means the result is stale."""
    regions = current_regions(chapter) if regions is None else regions
    return {"regions": region_fingerprints(regions), "inputs": hash_inputs(chapter, patterns)}


def figure_identity(chapter: Chapter, name: str,
                    regions: dict[str, list[Region]] | None = None) -> dict:
    """The code identity one figure file records in its provenance (and check compares)."""
    return code_identity(chapter, list(chapter.meta["figures"]["inputs"].get(name, [])), regions)


def config_hash(chapter: Chapter, regions: dict[str, list[Region]] | None = None) -> str:
    """Identity of the default run a wall-clock row timed: its command line plus the code.
    The defaults live in the `setup` region, so the region fingerprints pin the config."""
    identity = {"command": chapter.meta["wallclock"]["command"],
                **code_identity(chapter, list(chapter.meta["code"]["run_inputs"]), regions)}
    blob = json.dumps(identity, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


# ---------------------------------------------------------------- the ledger
LEDGER_NOTE = ("Blessed region fingerprints. Rewrite only with `python -m site_render bless`, "
               "after reviewing the change; `check` compares the code against this file.")


def read_ledger(chapter: Chapter) -> dict[str, dict[str, str]]:
    rel = chapter.rel("ledger")
    try:
        data = json.loads(chapter.path(rel).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ChapterError(f"{rel}: no ledger yet: review the regions, then run "
                           "`python -m site_render bless`") from None
    except json.JSONDecodeError as err:
        raise ChapterError(f"{rel}:{err.lineno}: not valid JSON ({err.msg})") from None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict):
        raise ChapterError(f"{rel}: expected an object with a 'files' map")
    return files


def write_ledger(chapter: Chapter, fingerprints: dict[str, dict[str, str]]) -> None:
    text = json.dumps({"note": LEDGER_NOTE, "files": fingerprints}, indent=2) + "\n"
    write_text_atomic(chapter.path(chapter.rel("ledger")), text)


# ---------------------------------------------------------------- figures
def load_figure(chapter: Chapter, name: str) -> dict:
    rel = chapter.figure_rel(name)
    command = chapter.meta["figures"]["command"]
    try:
        data = json.loads(chapter.path(rel).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ChapterError(f"{rel}: missing: run `{command}`") from None
    except json.JSONDecodeError as err:
        raise ChapterError(f"{rel}:{err.lineno}: not valid JSON ({err.msg}): re-run `{command}`"
                           ) from None
    if not isinstance(data, dict) or not isinstance(data.get("provenance"), dict):
        raise ChapterError(f"{rel}: no provenance block: re-run `{command}`")
    return data


# ---------------------------------------------------------------- wall-clock ledger
@dataclasses.dataclass
class WallclockRow:
    line: int
    tier: str
    minutes: str
    config_hash: str
    commit: str
    date: str
    status: str

    def as_dict(self) -> dict[str, str]:
        return {k: getattr(self, k) for k in WALLCLOCK_FIELDS}


def read_wallclock(chapter: Chapter) -> list[WallclockRow]:
    rel = chapter.rel("wallclock")
    try:
        text = chapter.path(rel).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ChapterError(f"{rel}: not found") from None
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames != WALLCLOCK_FIELDS:
        raise ChapterError(f"{rel}:1: header must be {','.join(WALLCLOCK_FIELDS)}, "
                           f"got {','.join(reader.fieldnames or [])}")
    rows = []
    for record in reader:
        if None in record or any(v is None for v in record.values()):
            raise ChapterError(f"{rel}:{reader.line_num}: expected {len(WALLCLOCK_FIELDS)} fields")
        fields = {k: record[k].strip() for k in WALLCLOCK_FIELDS}
        rows.append(WallclockRow(reader.line_num, **fields))
    return rows


def write_wallclock(chapter: Chapter, rows: list[WallclockRow]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, WALLCLOCK_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row.as_dict())
    write_text_atomic(chapter.path(chapter.rel("wallclock")), out.getvalue())



# ---------------------------------------------------------------- learner time per exercise
CHECKTIME_FIELDS = ["exercise", "check_seconds", "commit", "date"]


def read_checktimes(chapter: Chapter) -> dict[str, float]:
    """Measured seconds of `python -m graders check EX` (chapter/checktime.csv, written by
    `python -m site_render measure --checks`); {} when not measured yet."""
    rel = "chapter/checktime.csv"
    try:
        text = chapter.path(rel).read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames != CHECKTIME_FIELDS:
        raise ChapterError(f"{rel}:1: header must be {','.join(CHECKTIME_FIELDS)}")
    out = {}
    for record in reader:
        try:
            out[record["exercise"].strip()] = float(record["check_seconds"])
        except (TypeError, ValueError):
            raise ChapterError(f"{rel}:{reader.line_num}: check_seconds must be a number"
                               ) from None
    return out


def write_checktimes(chapter: Chapter, rows: list[dict[str, str]]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, CHECKTIME_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    write_text_atomic(chapter.path("chapter/checktime.csv"), out.getvalue())


def learner_minutes(chapter: Chapter, exercises: list) -> dict[str, tuple[int, str]]:
    """Estimated learner time per exercise: the reading-and-thinking minutes and the number of
    runs its metadata declares (EXERCISE["effort"]), with the measured check time, rounded up
    to whole minutes. An exercise whose check time is not measured gets no estimate."""
    try:
        measured = read_checktimes(chapter)
    except ChapterError:
        return {}
    out = {}
    for view in exercises:
        ex, effort = view.id, view.effort
        if ex not in measured or not isinstance(effort, dict):
            continue
        reading, runs = effort.get("reading_minutes", 0), effort.get("runs", 1)
        total = reading + runs * measured[ex] / 60
        out[ex] = (max(1, int(-(-total // 1))),
                   f"{reading} min to read and think, plus {runs} run(s) of the check at "
                   f"{measured[ex]:.1f} s each (measured)")
    return out
