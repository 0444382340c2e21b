"""`python -m graders grade-dir DIR ...`: the command around batch.py's grading of a class.

It checks the options and the files it will write before anything is graded, keeps the
journal (journal.py: every submission appended the moment it is graded; `--resume` grades only
what it lacks, `--only` regrades named folders of a class graded before, `--shard K/N` one
share of the class), stops cleanly on Ctrl-C, SIGTERM and SIGHUP, and writes the class's files
(gradebook.py) from the journal alone at the end of every run that started grading.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graders.evaluator.sandbox import unavailable as sandbox_unavailable
from graders.evaluator.text import escaped
from graders.instructor import gradebook, journal
from graders.instructor.batch import (
    BatchError,
    ClassResults,
    Say,
    class_arguments,
    class_exercises,
    grade_class,
)
from graders.instructor.roster import RosterCheck, RosterError, check_roster, read_roster
from graders.instructor.shards import ShardError, parse_shard, shard_entry, shard_of
from graders.instructor.summary import CSV_COLUMNS, summary_rows, summary_text
from graders.metadata import ROOT, Exercise
from graders.profiles import grading_key, keeps_the_key, use_course_key
from graders.results import (
    ExerciseResult,
    no_score,
    result_key,
)


def unwritable(target: Path) -> str:
    """'' when a file can be written at `target` (checked before grading starts), else why."""
    if target.is_dir():
        return f"{target} is a folder; give a file name"
    if not target.parent.is_dir():
        return f"{target}: its folder does not exist"
    try:
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}."):
            pass
    except OSError as err:
        return f"{target}: cannot write there ({err.strerror})"
    return ""


def _beside_json(json_path: str | None, suffix: str, ext: str = ".csv") -> Path:
    """NAME-<suffix><ext> beside --json NAME.json, else grade-dir-<suffix><ext> here."""
    if json_path:
        return Path(json_path).with_name(f"{Path(json_path).stem}-{suffix}{ext}")
    return Path(f"grade-dir-{suffix}{ext}")


def output_files(json_path: str | None, csv_path: str | None, gradebook_path: str | None,
                 journal_path: str | None, lms: str | None, lms_path: str | None
                 ) -> tuple[Path, Path, Path, Path | None, list[Path]]:
    """Where a class's files go (summary, gradebook, journal, LMS gradebook: beside --json
    unless named), and all of them; BatchError when two are the same file."""
    csv_target = Path(csv_path) if csv_path else _beside_json(json_path, "summary")
    book_target = Path(gradebook_path) if gradebook_path else _beside_json(json_path,
                                                                            "gradebook")
    journal_target = Path(journal_path) if journal_path else _beside_json(json_path, "journal",
                                                                          ".jsonl")
    lms_target = (Path(lms_path) if lms_path else _beside_json(json_path, lms)) if lms else None
    targets = ([Path(json_path)] if json_path else []) + [csv_target, book_target,
                                                           journal_target] + \
        ([lms_target] if lms_target else [])
    if len({t.resolve() for t in targets}) < len(targets):
        raise BatchError("--json, --csv, --gradebook, --journal and --lms-csv must be "
                         "different files")
    return csv_target, book_target, journal_target, lms_target, targets


@keeps_the_key   # it grades with the course's key, and puts the variable back when it returns
def grade_dir_command(directory: Path, *, root: Path = ROOT, json_path: str | None = None,
                      csv_path: str | None = None, workers: int | None = None,
                      timeout: float | None = None, time_limit: float | None = None,
                      no_sandbox: bool = False, say: Say = print,
                      gradebook_path: str | None = None, journal_path: str | None = None,
                      resume: bool = False, roster_path: str | None = None,
                      lms: str | None = None, lms_path: str | None = None,
                      only: list[str] | None = None, shard: str | None = None) -> int:
    """The CLI command: grade, journal each submission as it is graded, then write the JSON
    and the CSVs from the journal and print the summary. Exit 0 when every item of every
    submission is complete, 1 otherwise; 2 on bad usage (BatchError) and when stopped by
    Ctrl-C, SIGTERM or SIGHUP (what was graded is written all the same). `resume`: take the
    journal's results and grade only the submissions it lacks. `roster_path`: the roster
    (roster.py) the folders are matched to; `lms` ("canvas"): also write that LMS's gradebook
    (at `lms_path`). `only`: regrade these folders of a class graded before and rewrite its
    files; `shard` ("K/N"): grade that share of the class (shards.py)."""
    csv_target, book_target, journal_target, lms_target, targets = output_files(
        json_path, csv_path, gradebook_path, journal_path, lms, lms_path)
    for problem in filter(None, map(unwritable, targets)):
        raise BatchError(problem)
    # a wrong argument is said before a missing sandbox
    folders, _, timeout = class_arguments(directory, workers, timeout)
    plan = _plan(folders, roster_path=roster_path, lms=lms, lms_path=lms_path, only=only,
                 shard=shard, resume=resume, json_path=json_path)
    _sandbox_or_refuse(no_sandbox)
    exercises = class_exercises(root)
    header = _course_header(root, exercises, directory, plan, sandbox=not no_sandbox,
                            timeout=timeout, time_limit=time_limit)
    if only:
        book, previous = _open_for_only(journal_target, header, exercises, plan.only, say)
    else:
        book, previous = _open_journal(journal_target, header, exercises, resume, say)
    if no_sandbox:
        say("WARNING: --no-sandbox: submissions run unconfined, as this user")
    start = time.monotonic()
    stopped = ""
    with _stop_signals() as signals:
        try:
            grade_class(directory, root=root, workers=workers, timeout=timeout,
                        time_limit=time_limit, sandbox=not no_sandbox, say=say,
                        previous=previous, chosen=plan.chosen,
                        on_graded=lambda name, found: book.append(
                            result_key(name), [found[e.id].to_dict() for e in exercises]))
            book.finish()
        except KeyboardInterrupt:
            stopped = signals.received or "Ctrl-C"
        finally:
            signals.armed = False
            book.close()
            # the files are built from the journal alone, whatever happened above
            results, rows = _write_class_files(
                plan, folders, exercises, header, stopped, time.monotonic() - start,
                journal_target=journal_target, json_path=json_path, csv_target=csv_target,
                book_target=book_target, lms_target=lms_target)
    files = "; ".join([f"summary: {csv_target}", f"gradebook: {book_target}",
                       *([f"{lms} gradebook: {lms_target}"] if lms_target else []),
                       *([f"Gradescope results: {json_path}"] if json_path else []),
                       f"journal: {journal_target}"])
    return _say_outcome(say, plan, results, rows, len(folders), stopped, no_sandbox,
                        journal_target, files)


def _say_outcome(say: Say, plan: _Plan, results: ClassResults, rows: list[dict], total: int,
                 stopped: str, no_sandbox: bool, journal_target: Path, files: str) -> int:
    """The summary grade-dir prints at the end, and its exit status."""
    say("")
    say(summary_text(rows))
    for line in plan.check.lines() if plan.check else []:
        say(line)
    if no_sandbox:
        say("Graded WITHOUT a sandbox (--no-sandbox).")
    records = journal.read(journal_target).records
    graded = sum(result_key(f.name) in records for f in plan.written)
    say(_what_was_graded(plan, graded, total, results.seconds))
    say(files)
    if stopped:
        say(f"Stopped by {stopped}: the {len(plan.written) - graded} submission(s) not graded "
            "are marked so in the results; the same command with --resume grades only those.")
        return 2
    return 0 if results.complete() else 1


def _sandbox_or_refuse(no_sandbox: bool) -> None:
    missing = sandbox_unavailable()
    if missing and not no_sandbox:
        raise BatchError(f"grade-dir runs every submission in a sandbox, and {missing}; "
                         "or pass --no-sandbox to grade without one (said in every result)")


def _course_header(root: Path, exercises: list[Exercise], directory: Path, plan: _Plan, *,
                   sandbox: bool, timeout: float, time_limit: float | None) -> dict:
    """The journal's header: what makes two runs the same grading. The examples are drawn
    from the course's key (set here), which learners' checkouts do not hold; a journal written
    under another key is another grading."""
    use_course_key(root)
    return journal.course(root, exercises, Path(directory).resolve(), {
        "profile": os.environ.get("HYPOTHESIS_PROFILE", "learner"), "sandbox": sandbox,
        "timeout": timeout, "time_limit": time_limit,
        "key": hashlib.sha256(grading_key().encode("utf-8")).hexdigest()[:16],
        **({"shard": shard_text(plan.shard)} if plan.shard else {})})


def _write_class_files(plan: _Plan, folders: list[Path], exercises: list[Exercise],
                       header: dict, stopped: str, seconds: float, *, journal_target: Path,
                       json_path: str | None, csv_target: Path, book_target: Path,
                       lms_target: Path | None) -> tuple[ClassResults, list[dict]]:
    """The class's files, built from the journal alone: (the results, the summary's rows)."""
    results = from_journal(journal_target, plan.written, exercises, stopped, seconds)
    rows = summary_rows(results)
    entry = None
    if plan.shard:
        # what the journal holds (a stopped run's "not graded" placeholders are no results:
        # merge refuses the shard until --resume has graded them)
        done = journal.read(journal_target).records
        entry = shard_entry(*plan.shard, [result_key(f.name) for f in folders], header,
                            {result_key(f.name): done[result_key(f.name)]
                             for f in plan.written if result_key(f.name) in done})
    try:
        gradebook.write_class_files(
            results, json_path=Path(json_path) if json_path else None, summary_path=csv_target,
            gradebook_path=book_target, summary_rows=rows, summary_columns=CSV_COLUMNS,
            check=plan.check, canvas_path=lms_target, shard=entry)
    except OSError as err:
        raise BatchError(f"cannot write the results: {err}") from None
    return results, rows


def _what_was_graded(plan: _Plan, graded: int, total: int, seconds: float) -> str:
    """The summary's line saying how much of the class this run graded."""
    if plan.only:
        return (f"\nRegraded {len(plan.only)} submission(s) ("
                + ", ".join(escaped(k) for k in sorted(plan.only)) + "); the class's files now "
                f"hold {graded} of {len(plan.written)} submission(s) graded")
    if plan.shard:
        return (f"\nShard {shard_text(plan.shard)}: {len(plan.written)} of the class's "
                f"{total} submission folder(s); graded {graded} in {seconds:.1f} s; join the "
                "shards' JSON files with python -m graders merge")
    return f"\nGraded {graded} of {total} submission(s) in {seconds:.1f} s"


@dataclasses.dataclass
class _Plan:
    """What one grade-dir run grades and writes, from its options."""
    written: list[Path]                    # the folders the files hold, in class order
    chosen: Callable[[str], bool] | None   # the folders graded now (None: all of them)
    check: RosterCheck | None = None
    shard: tuple[int, int] | None = None
    only: set[str] = dataclasses.field(default_factory=set)   # --only's results keys


def _plan(folders: list[Path], *, roster_path: str | None, lms: str | None,
          lms_path: str | None, only: list[str] | None, shard: str | None, resume: bool,
          json_path: str | None) -> _Plan:
    """The run's roster, shard and --only folders, or the BatchError saying which option is
    wrong (before anything is graded)."""
    keys = [result_key(f.name) for f in folders]
    check = None
    if roster_path:
        try:
            check = check_roster(read_roster(Path(roster_path)), keys)
        except RosterError as err:
            raise BatchError(str(err)) from None
    if lms and check is None:
        raise BatchError(f"--lms {lms} needs --roster FILE: the LMS matches learners by the "
                         "SIS ids the roster gives each folder")
    if lms_path and not lms:
        raise BatchError("--lms-csv needs --lms canvas")
    if only and (resume or shard):
        raise BatchError("--only regrades named folders of a graded class; it does not go "
                         "with " + ("--resume" if resume else "--shard"))
    if shard:
        if not json_path:
            raise BatchError("--shard needs --json PATH: merge joins the shards' JSON files")
        try:
            index, count = parse_shard(shard)
        except ShardError as err:
            raise BatchError(str(err)) from None
        mine = [f for f, k in zip(folders, keys, strict=True) if shard_of(k, count) == index]
        return _Plan(mine, lambda name: shard_of(result_key(name), count) == index, check,
                     (index, count))
    if only:
        by_name = {f.name: result_key(f.name) for f in folders}
        by_name.update({k: k for k in keys})   # a key as the JSON writes it names it too
        unknown = [n for n in only if n.rstrip("/") not in by_name]
        if unknown:
            shown = ", ".join(repr(escaped(n)) for n in unknown)
            raise BatchError(f"--only: {shown} is not a submission folder of "
                             f"{folders[0].parent if folders else 'the class'}; nothing was "
                             "graded (the names are the folders' names)")
        recorded = gradebook.recorded_roster(Path(json_path)) if json_path else None
        if recorded is not None and not roster_path:
            raise BatchError(f"--only: {json_path} was made with --roster {escaped(recorded)}; "
                             "give --roster (and --lms) again, or the class's roster entry and "
                             "LMS gradebook would be dropped or left stale")
        wanted = {by_name[n.rstrip("/")] for n in only}
        return _Plan(folders, lambda name: result_key(name) in wanted, check, only=wanted)
    return _Plan(folders, None, check)


def shard_text(shard: tuple[int, int]) -> str:
    return f"{shard[0]}/{shard[1]}"


def _open_for_only(path: Path, header: dict, exercises: list[Exercise], keys: set[str],
                   say: Say) -> tuple[journal.Journal, dict[str, dict[str, ExerciseResult]]]:
    """The class's journal, opened to add the regraded submissions, and every result it holds
    but those of `keys`. Refused when there is none, or when it was written for other harness
    code, exercises or settings (the class folder may have moved)."""
    if not path.exists():
        raise BatchError(f"--only regrades submissions of a class graded before, and there is "
                         f"no journal at {path}: give the --json (or --journal) of that run, "
                         "or grade the whole class first")
    try:
        state = journal.read(path)
        found = state.header.get("course") or {}
        mine = {k: v for k, v in header.items() if k != "directory"}
        theirs = {k: v for k, v in found.items() if k != "directory"}
        if mine != theirs:
            raise BatchError(f"--only: {path} was written by a run that differs in "
                             f"{journal._differences(theirs, mine)}; regrading some learners "
                             "now would mix two gradings: grade the whole class again")
        book, state = journal.Journal.resume(path, found)
    except journal.JournalError as err:
        raise BatchError(str(err)) from None
    try:
        previous = {key: results_of(records, exercises) for key, records in state.records.items()
                    if key not in keys}
    except (TypeError, ValueError, KeyError) as err:
        book.close()
        raise BatchError(f"{path}: a record cannot be read ({type(err).__name__}: {err}); "
                         "grade the whole class again") from None
    return book, previous


def _open_journal(path: Path, header: dict, exercises: list[Exercise], resume: bool,
                  say: Say) -> tuple[journal.Journal, dict[str, dict[str, ExerciseResult]]]:
    """The run's journal, and (resuming) the results it already holds, by result key."""
    try:
        if not resume or not path.exists():
            if resume:
                say(f"--resume: there is no journal at {path} yet; grading every submission")
            return journal.Journal.start(path, header), {}
        book, state = journal.Journal.resume(path, header)
    except journal.JournalError as err:
        raise BatchError(str(err)) from None
    if state.torn:
        say(f"{path}: its last line was cut short (a run was killed while writing it); "
            "that submission is graded again")
    try:
        previous = {key: results_of(records, exercises) for key, records in state.records.items()}
    except (TypeError, ValueError, KeyError) as err:
        book.close()
        raise BatchError(f"{path}: a record cannot be read ({type(err).__name__}: {err}); "
                         "delete the journal to grade everything again") from None
    return book, previous


def results_of(records: list[dict], exercises: list[Exercise]) -> dict[str, ExerciseResult]:
    found = {r.exercise: r for r in map(ExerciseResult.from_dict, records)}
    for exercise in exercises:
        if exercise.id not in found:
            raise KeyError(f"no result for {exercise.id}")
    return {e.id: found[e.id] for e in exercises}


def from_journal(path: Path, folders: list[Path], exercises: list[Exercise], stopped: str = "",
                 seconds: float = 0.0) -> ClassResults:
    """The class's results as the journal at `path` holds them, one per folder in folder
    order (so a resumed run's files equal an uninterrupted run's); a folder it lacks gets an
    error verdict saying it was not graded."""
    records = journal.read(path).records
    by_submission = {}
    for folder in folders:
        key = result_key(folder.name)
        if key in records:
            by_submission[folder.name] = results_of(records[key], exercises)
            continue
        why = f"grading was stopped by {stopped}" if stopped else "grading was stopped"
        by_submission[folder.name] = {e.id: no_score(e, f"Not graded: {why} before this "
                                                       "submission was; grade-dir --resume "
                                                       "grades it") for e in exercises}
    return ClassResults(exercises, by_submission, seconds)


class _Signals:
    received = ""     # the stop signal that arrived first, as the summary names it
    armed = True      # False once the results are being written: nothing may cut that short


@contextlib.contextmanager
def _stop_signals() -> Iterator[_Signals]:
    """SIGTERM and SIGHUP handled as Ctrl-C is (a KeyboardInterrupt in the grading, so the
    workers are stopped and what was graded is written); the first one only: later ones, and
    any while the results are written, are ignored."""
    signals = _Signals()

    def stop(signum: int, frame: Any) -> None:
        if signals.armed and not signals.received:
            signals.received = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else \
                signal.Signals(signum).name
            raise KeyboardInterrupt(signals.received)

    old = {s: signal.signal(s, stop) for s in journal.STOP_SIGNALS}
    try:
        yield signals
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)

