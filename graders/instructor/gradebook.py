"""The files a class grading leaves: the class JSON, the summary CSV, the per-learner
gradebook and, with `--lms canvas`, a gradebook Canvas imports as it is. grade-dir,
`grade-dir --only` and `merge` all write them here, from the same ClassResults, so the three
ways of getting a class's results write the same bytes.

The plain gradebook's columns are `key,student,[sis_id,login,name,section,roster,]ex1,...,
review,total`; `review` names what to look at by hand (a prediction record whose claimed run
disagrees with the grader's own run, as "ex1: claimed run disagrees"). `key` is the
learner's key in the class JSON, exactly (a program joins on it; read it with a CSV reader,
not a spreadsheet, since a key may look like a formula). `student` is the
same name for people: control characters written out and, when it starts with =, +, -, @, a
tab or a carriage return, a leading apostrophe, so a spreadsheet never runs it as a formula.
The roster columns appear with `--roster`; `roster` is `ok`, `unknown` or `duplicate`.

The Canvas gradebook follows Canvas's gradebook CSV: the columns Student, ID, SIS User ID,
SIS Login ID and Section, then one column per exercise (a new assignment on import), a
"Points Possible" row right after the header, then one row per roster learner with exactly
one folder, in roster order. ID (Canvas's own user id) is left empty: Canvas matches on the
SIS User ID and SIS Login ID. Unknown, missing and duplicate learners get no row (they are
named in the summary). Student is a display name and is defused like `student`; the ids are
written as the roster holds them, since Canvas must match them exactly.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graders.evaluator.text import escaped
from graders.instructor.roster import RosterCheck
from graders.metadata import Exercise
from graders.results import ExerciseResult, result_key
from reference.atomic import write_json_atomic, write_text_atomic

if TYPE_CHECKING:
    from graders.instructor.batch import ClassResults

KEY = "key"            # the gradebook column holding the class JSON's key, exactly
STUDENT = "student"    # the same name, safe to show in a spreadsheet
ROSTER_COLUMNS = ("sis_id", "login", "name", "section", "roster")
CANVAS_IDS = ("Student", "ID", "SIS User ID", "SIS Login ID", "Section")
POINTS_POSSIBLE = "Points Possible"
LMS_FORMATS = ("canvas",)
# The class JSON's own entry beside the learners' ones: a key holding a "/", which no folder
# name can (so it never meets a learner's key). Present only when a run has something to say
# about the class as a whole: a roster, or the shard it is.
CLASS_ENTRY = "/class"
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def display(text: str) -> str:
    """A name as a spreadsheet may show it: control characters written out, and one that a
    spreadsheet would read as a formula with a leading apostrophe (what spreadsheets take as
    "text")."""
    shown = escaped(text)
    return f"'{shown}" if shown[:1] in FORMULA_STARTS else shown


# The column before the total: what an instructor should look at by hand, e.g. "ex1: claimed
# run disagrees" (a prediction record whose claimed outcome the grader's own run of its
# configuration did not reproduce: graders/predict/rerun.py). Empty for most learners.
REVIEW = "review"


def gradebook_columns(exercises: list[Exercise], roster: bool = False) -> tuple[str, ...]:
    return (KEY, STUDENT, *(ROSTER_COLUMNS if roster else ()), *(e.id for e in exercises),
            REVIEW, "total")


def review_text(found: dict[str, ExerciseResult], exercises: list[Exercise]) -> str:
    return "; ".join(f"{e.id}: {found[e.id].extra_data.get('run_verdict')}" for e in exercises
                     if found[e.id].extra_data.get("claimed_run_disagrees") is True)


def _points(value: float) -> str:
    return f"{round(value, 6):g}"


def gradebook_rows(results: ClassResults, check: RosterCheck | None = None) -> list[dict]:
    """One row per learner (in submission order): the key, the name to show, the roster's
    ids when there is one, the points of each exercise and the total."""
    rows = []
    for name, found in results.by_submission.items():
        key = result_key(name)
        row: dict[str, Any] = {KEY: key, STUDENT: display(key)}
        if check is not None:
            learner = check.learners.get(key)
            row.update(sis_id=learner.sis_id if learner else "",
                       login=learner.login if learner else "",
                       name=display(learner.name) if learner else "",
                       section=display(learner.section) if learner else "",
                       roster="ok" if learner else "duplicate" if key in check.ambiguous
                       else "unknown")
        for exercise in results.exercises:
            row[exercise.id] = _points(found[exercise.id].score)
        row["total"] = _points(sum(found[e.id].score for e in results.exercises))
        row[REVIEW] = review_text(found, results.exercises)
        rows.append(row)
    return rows


def canvas_header(exercises: list[Exercise]) -> list[str]:
    return [*CANVAS_IDS, *(f"{e.id}: {e.title}" if e.title else e.id for e in exercises)]


def canvas_rows(results: ClassResults, check: RosterCheck) -> list[list[str]]:
    """Canvas's gradebook: the header, the Points Possible row, one row per matched learner."""
    by_key = {result_key(name): found for name, found in results.by_submission.items()}
    rows = [canvas_header(results.exercises),
            [POINTS_POSSIBLE, "", "", "", "", *(_points(e.points) for e in results.exercises)]]
    for key, learner in sorted(check.learners.items(), key=lambda item: item[1].line):
        if key not in by_key:
            continue
        found = by_key[key]
        rows.append([display(learner.name or learner.login), "", escaped(learner.sis_id),
                     escaped(learner.login), escaped(learner.section),
                     *(_points(found[e.id].score) for e in results.exercises)])
    return rows


def csv_text(rows: list[dict] | list[list[str]], columns: tuple[str, ...] | None = None,
             end: str = "\r\n") -> str:
    """CSV text; `columns` for rows that are dicts. The gradebooks end lines with CRLF (RFC
    4180's): the csv module then quotes a cell holding a bare carriage return, which it leaves
    bare with LF line ends, so a key kept exactly cannot start a row of its own."""
    text = io.StringIO()
    if columns is not None:
        writer: Any = csv.DictWriter(text, fieldnames=columns, lineterminator=end)
        writer.writeheader()
    else:
        writer = csv.writer(text, lineterminator=end)
    writer.writerows(rows)
    return text.getvalue()


def class_entry(check: RosterCheck | None, shard: dict[str, Any] | None) -> dict[str, Any]:
    """The class JSON's CLASS_ENTRY: the roster check and (a shard's results) the shard."""
    entry: dict[str, Any] = {}
    if check is not None:
        entry["roster"] = check.to_json()
    if shard is not None:
        entry["shard"] = shard
    return entry


def write_class_files(results: ClassResults, *, json_path: Path | None, summary_path: Path,
                      gradebook_path: Path, summary_rows: list[dict],
                      summary_columns: tuple[str, ...], check: RosterCheck | None = None,
                      canvas_path: Path | None = None,
                      shard: dict[str, Any] | None = None) -> None:
    """Write the class's files, each atomically (a reader sees the old file or the new one)."""
    if json_path is not None:
        data = results.gradescope()
        entry = class_entry(check, shard)
        if entry:
            data[CLASS_ENTRY] = entry
        write_json_atomic(json_path, data)
    write_text_atomic(summary_path, csv_text(summary_rows, summary_columns, end="\n"))
    write_text_atomic(gradebook_path, csv_text(gradebook_rows(results, check),
                                               gradebook_columns(results.exercises,
                                                                 check is not None)))
    if canvas_path is not None and check is not None:
        write_text_atomic(canvas_path, csv_text(canvas_rows(results, check)))


def recorded_roster(path: Path) -> str | None:
    """The roster file the class JSON at `path` was made with, if it was (None when there is
    no such file, or it is not a class JSON)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    entry = data.get(CLASS_ENTRY) if isinstance(data, dict) else None
    roster = entry.get("roster") if isinstance(entry, dict) else None
    return str(roster.get("file", "")) if isinstance(roster, dict) else None


def learners_of(data: dict[str, Any]) -> dict[str, Any]:
    """A class JSON's learners alone (its CLASS_ENTRY left out)."""
    return {key: value for key, value in data.items() if key != CLASS_ENTRY}
