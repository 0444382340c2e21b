"""grade-dir's roster: which learner each submission folder is (`grade-dir DIR --roster FILE`).

The roster is a CSV written by the instructor (or exported from the SIS and trimmed): a header
`folder,sis_id,login` with optional `name` and `section` columns, in any order, then one row
per learner. `folder` is the submission folder's results key (its name, as the class JSON
writes it), `sis_id` the learner's SIS User ID, `login` their SIS Login ID. Nothing is guessed:
a folder matches the row whose `folder` cell is its key exactly (surrounding spaces, which
spreadsheets add, are ignored), and every folder without a row (unknown), every row without a
folder (missing) and every folder or sis_id on two rows (duplicate) is named, in the printed
summary and in the class JSON. A folder whose row is ambiguous (a duplicate folder, or a
sis_id shared with another row) is mapped to no learner: an LMS import would otherwise grade
one learner twice, or two learners as one.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import hashlib
import io
from pathlib import Path
from typing import Any

from graders.evaluator.text import escaped

REQUIRED = ("folder", "sis_id", "login")
OPTIONAL = ("name", "section")
MAX_BYTES = 10 * 2**20   # far above any class's roster; a wrong file is refused, not read whole


class RosterError(Exception):
    """A roster that cannot be used (grade-dir exits 2 with this message)."""


@dataclasses.dataclass(frozen=True)
class Learner:
    """One roster row: its line in the file and its cells."""
    line: int
    folder: str
    sis_id: str
    login: str
    name: str = ""
    section: str = ""

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Roster:
    """A roster file as read: where it came from, its bytes' digest and its rows in order."""
    file: str
    sha256: str
    rows: list[Learner]


def read_roster(path: Path) -> Roster:
    """The roster at `path`, or the RosterError saying what is wrong and where."""
    path = Path(path)
    if path.exists() and not path.is_file():   # a folder or a FIFO: opening one would block
        raise RosterError(f"--roster {path}: not a regular file; give the roster CSV")
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_BYTES + 1)
    except OSError as err:
        raise RosterError(f"--roster {path}: cannot be read ({err.strerror})") from None
    if len(data) > MAX_BYTES:
        raise RosterError(f"--roster {path}: larger than {MAX_BYTES // 2**20} MB; is it the "
                          "roster CSV?")
    try:
        text = data.decode("utf-8-sig")   # a spreadsheet's export often starts with a BOM
    except UnicodeDecodeError as err:
        raise RosterError(f"--roster {path}: not UTF-8 text (byte {err.start}); save it as "
                          "CSV UTF-8") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        lines = [(reader.line_num, row) for row in reader]
    except csv.Error as err:
        raise RosterError(f"--roster {path}, line {reader.line_num}: not CSV ({err})") from None
    lines = [(number, row) for number, row in lines if any(cell.strip() for cell in row)]
    if not lines:
        raise RosterError(f"--roster {path} is empty; it needs the header "
                          f"{','.join(REQUIRED)} (and optionally {','.join(OPTIONAL)})")
    header = [cell.strip().lower() for cell in lines[0][1]]
    _check_header(path, header)
    rows = []
    for number, cells in lines[1:]:
        if len(cells) != len(header):
            raise RosterError(f"--roster {path}, line {number}: {len(cells)} cells where the "
                              f"header has {len(header)}")
        row = {column: cell.strip() for column, cell in zip(header, cells, strict=True)}
        for column in ("folder", "sis_id"):
            if not row[column]:
                raise RosterError(f"--roster {path}, line {number}: its {column} is empty")
        rows.append(Learner(number, **row))
    return Roster(str(path), hashlib.sha256(data).hexdigest(), rows)


def _check_header(path: Path, header: list[str]) -> None:
    shown = ",".join(escaped(h) for h in header)
    wanted = (f"the header must be {','.join(REQUIRED)}, optionally with "
              f"{' and '.join(OPTIONAL)} (any order)")
    unknown = [h for h in header if h not in REQUIRED + OPTIONAL]
    if unknown:
        raise RosterError(f"--roster {path}: unknown column(s) "
                          f"{', '.join(repr(escaped(h)) for h in unknown)} in its header "
                          f"({shown}); {wanted}")
    twice = sorted(h for h, n in collections.Counter(header).items() if n > 1)
    if twice:
        raise RosterError(f"--roster {path}: column(s) {', '.join(twice)} appear twice in its "
                          f"header ({shown}); {wanted}")
    lacking = [h for h in REQUIRED if h not in header]
    if lacking:
        raise RosterError(f"--roster {path}: its header ({shown}) lacks "
                          f"{', '.join(lacking)}; {wanted}")


@dataclasses.dataclass
class RosterCheck:
    """A roster held against a class's folders (by results key, in class order)."""
    roster: Roster
    learners: dict[str, Learner]          # key -> its one unambiguous row
    unknown: list[str]                    # keys of folders without a row
    missing: list[Learner]                # rows without a folder
    duplicates: list[dict[str, Any]]      # {"column", "value", "lines"}
    ambiguous: list[str]                  # keys of folders whose row is a duplicate

    def to_json(self) -> dict[str, Any]:
        return {"file": self.roster.file, "sha256": self.roster.sha256,
                "learners": {key: row.to_json() for key, row in self.learners.items()},
                "unknown": self.unknown, "missing": [row.to_json() for row in self.missing],
                "duplicates": self.duplicates, "ambiguous": self.ambiguous}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RosterCheck:
        learners = {key: Learner(**row) for key, row in data["learners"].items()}
        missing = [Learner(**row) for row in data["missing"]]
        rows = sorted([*learners.values(), *missing], key=lambda r: r.line)
        return cls(Roster(data["file"], data["sha256"], rows), learners,
                   list(data["unknown"]), missing, list(data["duplicates"]),
                   list(data["ambiguous"]))

    def lines(self) -> list[str]:
        """What the printed summary says about the roster: one line, and one per kind of
        problem, each naming every entry."""
        def names(keys: list[str]) -> str:
            return ", ".join(repr(escaped(k)) for k in keys)

        out = [f"Roster {escaped(self.roster.file)}: {len(self.learners)} folder(s) matched to "
               f"a learner, {len(self.unknown)} unknown, {len(self.missing)} missing, "
               f"{len(self.duplicates)} duplicate(s)"]
        if self.unknown:
            out.append(f"  unknown (a folder the roster does not list; graded, in no LMS file): "
                       f"{names(self.unknown)}")
        if self.missing:
            out.append("  missing (a roster row with no folder): " + "; ".join(
                f"line {r.line} folder {escaped(r.folder)!r} sis_id {escaped(r.sis_id)!r}"
                for r in self.missing))
        if self.duplicates:
            out.append("  duplicate (left out of the LMS file until the roster is fixed): "
                       + "; ".join(f"{d['column']} {escaped(d['value'])!r} on lines "
                                   f"{', '.join(map(str, d['lines']))}"
                                   for d in self.duplicates))
        return out


def check_roster(roster: Roster, keys: list[str]) -> RosterCheck:
    """Match the roster's rows to the class's folders (`keys`: results keys in class order)."""
    by_folder: dict[str, list[Learner]] = collections.defaultdict(list)
    by_sis: dict[str, list[Learner]] = collections.defaultdict(list)
    for row in roster.rows:
        by_folder[row.folder].append(row)
        by_sis[row.sis_id].append(row)
    duplicates = [{"column": "folder", "value": folder, "lines": [r.line for r in rows]}
                  for folder, rows in by_folder.items() if len(rows) > 1]
    duplicates += [{"column": "sis_id", "value": sis, "lines": [r.line for r in rows]}
                   for sis, rows in by_sis.items() if len(rows) > 1]
    present = set(keys)
    learners, unknown, ambiguous = {}, [], []
    for key in keys:
        rows = by_folder.get(key, [])
        if not rows:
            unknown.append(key)
        elif len(rows) > 1 or len(by_sis[rows[0].sis_id]) > 1:
            ambiguous.append(key)
        else:
            learners[key] = rows[0]
    missing = [row for row in roster.rows if row.folder not in present]
    return RosterCheck(roster, learners, unknown, missing, duplicates, ambiguous)
