"""`python -m graders merge RESULTS... --json PATH`: the results of `grade-dir --shard K/N`
runs (shards.py) joined into what one grade-dir run over the whole class writes: the same
class JSON (the learners' results in class order, the roster check), the same summary and
gradebooks (gradebook.py writes both), and the class's journal, so that `grade-dir --only`
can later regrade a learner of a merged class.

Nothing is joined that was not graded alike. Refused, saying which file and why: a file that
is not a shard's results; shards of different counts; a shard given twice (overlapping) or
not at all (missing); shards graded by other harness code, exercises, course key or settings
than each other (the class folder's path may differ between machines) or than this
checkout's exercises; shards that saw different class folders, or different rosters; a shard
whose folders are not its share of the class, or whose records lack one of them (a shard
stopped part-way: its --resume grades the rest).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from graders.evaluator.text import escaped
from graders.instructor import gradebook, journal
from graders.instructor.batch import BatchError, ClassResults, class_exercises
from graders.instructor.grade_dir import output_files, results_of, unwritable
from graders.instructor.roster import RosterCheck
from graders.instructor.shards import folder_name, shard_of
from graders.instructor.summary import CSV_COLUMNS, summary_rows, summary_text
from graders.metadata import ROOT
from graders.results import ExerciseResult, result_key

# what may differ between the shards' journal headers: where each machine saw the class
# folder, and which shard it graded
LOCAL = ("directory", "shard")


def _load(path: Path) -> dict[str, Any]:
    """A shard's class entry, or the BatchError saying why `path` is none."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise BatchError(f"merge: {path} cannot be read ({err.strerror})") from None
    except ValueError as err:
        raise BatchError(f"merge: {path} is not JSON ({err})") from None
    entry = data.get(gradebook.CLASS_ENTRY) if isinstance(data, dict) else None
    shard = entry.get("shard") if isinstance(entry, dict) else None
    kinds = {"index": int, "count": int, "graded": list, "class": list, "course": dict,
             "records": dict}
    if not isinstance(shard, dict) or any(not isinstance(shard.get(k), t)
                                          for k, t in kinds.items()) or \
            not all(isinstance(k, str) for k in shard["graded"] + shard["class"]) or \
            not all(isinstance(v, list) for v in shard["records"].values()):
        raise BatchError(f"merge: {path} is not a shard's results (grade-dir DIR --shard K/N "
                         "--json PATH writes them)")
    return {"path": path, "shard": shard, "roster": entry.get("roster")}


def _differences(found: dict, wanted: dict) -> str:
    names = {"code_sha256": "harness code (grader version)", "exercises": "exercise set",
             "key": "grading-key fingerprint"}
    keys = sorted(k for k in set(found) | set(wanted)
                  if k not in LOCAL and found.get(k) != wanted.get(k))
    return ", ".join(names.get(k, f"{k} ({found.get(k)!r} against {wanted.get(k)!r})")
                     for k in keys)


def _roster_check(entry: dict | None) -> dict | None:
    """A shard's roster check less the roster file's path (provenance: each machine may
    have read its copy from another place); its digest stays."""
    return {k: v for k, v in entry.items() if k != "file"} if entry else None


def joined(paths: list[Path], root: Path = ROOT) -> tuple[ClassResults, RosterCheck | None,
                                                          dict[str, Any]]:
    """The whole class's results from its shards' JSON files, its roster check, and the
    journal header of one run over the class; BatchError when the shards do not join."""
    shards = [_load(p) for p in paths]
    first = shards[0]
    count = first["shard"]["count"]
    _every_shard_once(shards, count)
    course = first["shard"]["course"]
    _one_grading(shards, course)
    exercises = class_exercises(root)
    here = [[e.id, e.meta.get("version", 1), e.points] for e in exercises]
    if course.get("exercises") != here:
        raise BatchError(f"merge: the shards were graded with another exercise set than this "
                         f"checkout's ({course.get('exercises')} against {here})")
    class_keys = first["shard"]["class"]
    records = _records(shards, class_keys, count)
    try:
        by_submission: dict[str, dict[str, ExerciseResult]] = {
            folder_name(key): results_of(records[key], exercises) for key in class_keys}
    except (TypeError, ValueError, KeyError) as err:
        raise BatchError(f"merge: a shard's record cannot be read ({type(err).__name__}: "
                         f"{err})") from None
    roster = RosterCheck.from_json(first["roster"]) if first["roster"] else None
    header = {k: v for k, v in course.items() if k != "shard"}
    return ClassResults(exercises, by_submission, 0.0), roster, header


def _every_shard_once(shards: list[dict], count: int) -> None:
    """Shards 1..count of one split, each given once; BatchError otherwise."""
    first = shards[0]
    for s in shards:
        if s["shard"]["count"] != count:
            raise BatchError(f"merge: {s['path']} is shard {s['shard']['index']} of "
                             f"{s['shard']['count']}, {first['path']} one of {count}: shards of "
                             "different gradings")
    by_index: dict[int, Path] = {}
    for s in shards:
        index = s["shard"]["index"]
        if index in by_index:
            raise BatchError(f"merge: shard {index}/{count} is given twice ({by_index[index]} "
                             f"and {s['path']}): overlapping shards")
        by_index[index] = s["path"]
    absent = [k for k in range(1, count + 1) if k not in by_index]
    if absent:
        raise BatchError(f"merge: shard(s) {', '.join(f'{k}/{count}' for k in absent)} "
                         f"missing (given: {', '.join(str(k) for k in sorted(by_index))}); "
                         "every shard of the class is needed")


def _one_grading(shards: list[dict], course: dict) -> None:
    """The shards were graded alike: the same course header, class folders and roster."""
    first = shards[0]
    for s in shards[1:]:
        differs = _differences(s["shard"]["course"], course)
        if differs:
            raise BatchError(f"merge: {s['path']} and {first['path']} were graded with "
                             f"different {differs}: mismatched shards, not one grading")
        if s["shard"]["class"] != first["shard"]["class"]:
            theirs, mine = set(s["shard"]["class"]), set(first["shard"]["class"])
            odd = sorted((theirs - mine) | (mine - theirs))[:3]
            raise BatchError(f"merge: {s['path']} and {first['path']} saw different class "
                             f"folders (e.g. {', '.join(repr(escaped(k)) for k in odd)}): "
                             "grade every shard from the same class folder")
        if _roster_check(s["roster"]) != _roster_check(first["roster"]):
            raise BatchError(f"merge: {s['path']} and {first['path']} were graded with "
                             "different rosters (or one without --roster)")


def _records(shards: list[dict], class_keys: list[str], count: int) -> dict[str, list[dict]]:
    """Every folder's record, each from the one complete shard whose share it is."""
    owner: dict[str, Path] = {}
    records: dict[str, list[dict]] = {}
    for s in shards:
        shard, path = s["shard"], s["path"]
        share = [k for k in class_keys if shard_of(k, count) == shard["index"]]
        for key in shard["graded"]:
            if key in owner:
                raise BatchError(f"merge: {escaped(key)!r} is in {owner[key]} and {path}: "
                                 "overlapping shards")
            owner[key] = path
        if shard.get("complete") is not True:
            left = len(share) - len(shard["records"])
            raise BatchError(f"merge: {path} (shard {shard['index']}/{count}) was stopped "
                             f"before it graded {left} of its {len(share)} folder(s): run the "
                             "same grade-dir --shard command with --resume, then merge")
        if shard["graded"] != share or set(shard["records"]) != set(share):
            raise BatchError(f"merge: {path} does not hold exactly its share of the class "
                             f"(shard {shard['index']}/{count}); was it edited?")
        records.update(shard["records"])
    return records


def merge_command(paths: list[Path], *, root: Path = ROOT, json_path: str,
                  csv_path: str | None = None, gradebook_path: str | None = None,
                  journal_path: str | None = None, lms: str | None = None,
                  lms_path: str | None = None, say: Any = print) -> int:
    """The CLI command. Exit 0 when every item of every submission is complete, 1 otherwise,
    2 (BatchError) when the shards do not join."""
    if lms_path and not lms:
        raise BatchError("--lms-csv needs --lms canvas")
    csv_target, book_target, journal_target, lms_target, targets = output_files(
        json_path, csv_path, gradebook_path, journal_path, lms, lms_path)
    inputs = {p.resolve() for p in paths}
    for target in targets:
        if target.resolve() in inputs:
            raise BatchError(f"merge: {target} is one of the shards' files; write the class's "
                             "results to another file")
        problem = unwritable(target)
        if problem:
            raise BatchError(problem)
    results, check, header = joined(paths, root)
    if lms and check is None:
        raise BatchError(f"--lms {lms} needs the shards to have been graded with --roster FILE")
    rows = summary_rows(results)
    try:
        book = journal.Journal.start(journal_target, header)
    except journal.JournalError as err:
        raise BatchError(str(err)) from None
    try:
        for name, found in results.by_submission.items():
            book.append(result_key(name),
                        [found[e.id].to_dict() for e in results.exercises])
        book.finish()
    finally:
        book.close()
    try:
        gradebook.write_class_files(results, json_path=Path(json_path),
                                    summary_path=csv_target, gradebook_path=book_target,
                                    summary_rows=rows, summary_columns=CSV_COLUMNS,
                                    check=check, canvas_path=lms_target)
    except OSError as err:
        raise BatchError(f"cannot write the results: {err}") from None
    say(summary_text(rows))
    for line in check.lines() if check else []:
        say(line)
    say(f"\nMerged {len(paths)} shard(s): {len(results.by_submission)} submission(s); "
        f"results: {json_path}; summary: {csv_target}; gradebook: {book_target}"
        + (f"; {lms} gradebook: {lms_target}" if lms_target else "")
        + f"; journal: {journal_target}")
    complete = all(r.passed for found in results.by_submission.values() for r in found.values())
    return 0 if complete else 1
