"""`python -m graders`: status, check, predict, hint, run, promote, grade-dir, merge, draft
and autograder.

Exit codes (ARCHITECTURE.md, "Contracts"): 0 every graded item passes, 1 something fails (or
is not attempted), 2 bad usage or a broken environment. Every message names what went wrong;
no command ends in a bare traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from graders.metadata import (
    CODE_ROOT,
    ROOT,
    ROOT_ENV,
    Exercise,
    ExerciseNotFound,
    MetadataError,
    find_exercises,
    get_exercise,
    harness_root,
    root_problem,
)
from graders.results import ExerciseResult, gradescope_results, no_score
from reference.atomic import write_json_atomic

if TYPE_CHECKING:
    from graders.learner import ChapterEntry as LearnerEntry

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
LMS_FORMATS = ("canvas",)   # graders.instructor.gradebook writes each (not imported here)


class CliError(Exception):
    """Bad usage or a broken environment: printed as `error: ...`, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own exit code is 2 as well
        self.print_usage(sys.stderr)
        raise CliError(f"{message} (see {self.prog} --help)")


def _exercises(ids: list[str], root: Path) -> list[Exercise]:
    try:
        if not ids:
            found = find_exercises(root)
            if not found:
                raise CliError(f"no exercises found under {root / 'exercises'}")
            return found
        return [get_exercise(i, root) for i in ids]
    except (ExerciseNotFound, MetadataError) as err:
        raise CliError(str(err)) from None


def _grade(exercise: Exercise, impl: str | None, time_limit: float | None) -> ExerciseResult:
    from graders.grading import GraderUnavailable, UsageError, grade
    from graders.profiles import ProfileError
    try:
        return grade(exercise, impl, time_limit=time_limit)
    except (UsageError, GraderUnavailable, ProfileError, MetadataError) as err:
        raise CliError(str(err)) from None


def _missing(exercise_id: str, root: Path) -> LearnerEntry | None:
    """The chapter's entry for an id whose file is missing (None: not the chapter's, or there)."""
    from graders.learner import find_entry
    try:
        entry = find_entry(root, exercise_id)
    except MetadataError as err:
        raise CliError(str(err)) from None
    return entry if entry is not None and entry.missing else None


def _one_exercise(exercise_id: str, root: Path) -> Exercise:
    """One exercise for hint, run and watch: a missing file is said so, with its way back."""
    entry = _missing(exercise_id, root)
    if entry is not None:
        from graders.learner import missing_text
        raise CliError(missing_text(root, entry))
    return _exercises([exercise_id], root)[0]


def _say(text: str = "", file: Any = None) -> None:
    """Print learner-facing text with its math as plain text (graders/terminal.py)."""
    from graders.terminal import plain_math
    print(plain_math(text), file=file or sys.stdout)


def cmd_status(args: argparse.Namespace) -> int:
    from graders import learner
    try:
        entries = learner.chapter_exercises(args.root)
    except MetadataError as err:
        raise CliError(str(err)) from None
    if not entries:
        raise CliError(f"no exercises found under {args.root / 'exercises'}")
    rows = [learner.standing(args.root, entry, lambda e: _grade(e, None, args.time_limit),
                             args.time_limit) for entry in entries]
    notes = []
    for row in rows:
        entry = row.entry
        if row.state == "missing":
            near = learner.copies(args.root, entry.file)
        elif row.state == "not_attempted" and entry.exercise.kind != "predict":
            near = learner.copies(args.root, entry.file, entry.exercise.path)
        else:
            near = []
        if near:
            notes.append(f"{entry.id}: {learner.copies_text(near, entry.file, entry.id)}")
    table = []
    for row in rows:
        kind = row.entry.exercise.kind if row.entry.exercise else \
            learner.head_metadata(args.root, row.entry).get("kind", "?")
        table.append((row.entry.id, str(kind), row.state.replace("_", " "),
                      (row.next_step or "done").replace("\n", " ")))
    width = [max(len(r[i]) for r in table + [("id", "kind", "state", "")]) for i in range(3)]
    _say(f"{'id':<{width[0]}}  {'kind':<{width[1]}}  {'state':<{width[2]}}  next")
    for r in table:
        _say(f"{r[0]:<{width[0]}}  {r[1]:<{width[1]}}  {r[2]:<{width[2]}}  {r[3]}")
    for note in notes:
        _say(f"\n{note}")
    _say(f"\n{learner.summary_line(rows)}")
    if all(row.complete for row in rows):
        _say(learner.after_pass(args.root, rows))
    if any(row.state == "error" for row in rows):
        return EXIT_USAGE
    return EXIT_OK if all(row.complete for row in rows) else EXIT_FAIL


def cmd_check(args: argparse.Namespace) -> int:
    from graders import learner
    from graders.terminal import report_text
    items = _check_items(args)
    report = sys.stderr if args.json == "-" else sys.stdout
    results = []
    for item in items:
        if isinstance(item, learner.ChapterEntry):  # its file is missing
            text = learner.missing_text(args.root, item)
            meta = learner.head_metadata(args.root, item)
            shown = SimpleNamespace(id=item.id, title=meta.get("title", ""),
                                    kind=meta.get("kind", ""), points=meta.get("points", 1))
            results.append(no_score(shown, text, state="not_attempted", missing=True))
            print(text + "\n", file=report)
            continue
        path = Path(args.impl) if args.impl else item.path
        digest = learner.file_digest(path) if item.kind != "predict" else None
        result = _grade(item, args.impl, args.time_limit)
        if item.kind != "predict":
            learner.remember(item, result, path, args.time_limit, digest)
        results.append(result)
        print(report_text(result), file=report)
    done = sum(r.passed for r in results)
    print(f"{done} of {len(results)} exercises complete: "
          + ", ".join(f"{r.exercise} {'missing' if r.extra_data.get('missing') else r.state_label}"
                      for r in results), file=report)
    if done and args.impl is None:  # the loop closes: the model answer, then what is next
        known = {r.exercise: r for r in results if not r.extra_data.get("missing")}
        rows = learner.rows_for(args.root, lambda e: _grade(e, None, args.time_limit),
                                args.time_limit, known)
        if len(items) == 1:
            text = learner.closing_text(args.root, items[0], rows)
        else:
            text = learner.after_pass(args.root, rows)
        _say("\n" + text, file=report)
    if args.json is not None:
        _write_check_json(args.json, results, report)
    codes = [r.exit_code for r in results]
    return EXIT_USAGE if EXIT_USAGE in codes else EXIT_FAIL if EXIT_FAIL in codes else EXIT_OK


def _check_items(args: argparse.Namespace) -> list[Any]:
    """What `check` grades: the named exercises (an entry for each one whose file is
    missing), or the chapter's; CliError for a bad --impl."""
    from graders import learner
    if args.impl is not None:
        if len(args.exercises) != 1:
            raise CliError("--impl FILE grades FILE in place of one exercise's file: name "
                           "exactly one exercise, e.g.  python -m graders check ex3 --impl FILE")
        if not Path(args.impl).is_file():
            raise CliError(f"--impl {args.impl}: no such file")
    if args.exercises:
        missing = {i: _missing(i, args.root) for i in args.exercises}
        return [missing[i] or _exercises([i], args.root)[0] for i in args.exercises]
    try:
        items = [e.exercise or e for e in learner.chapter_exercises(args.root)]
    except MetadataError as err:
        raise CliError(str(err)) from None
    if not items:
        raise CliError(f"no exercises found under {args.root / 'exercises'}")
    return items


def _write_check_json(where: str, results: list, report: Any) -> None:
    """--json: Gradescope's results.json of the run, to stdout ("-") or a file."""
    data = gradescope_results(results)
    if where == "-":
        sys.stdout.write(json.dumps(data, indent=2, ensure_ascii=False) + "\n")
        return
    try:
        write_json_atomic(Path(where), data)
    except OSError as err:
        raise CliError(f"--json {where}: cannot write ({err})") from None
    print(f"wrote {where}", file=report)


def cmd_predict(args: argparse.Namespace) -> int:
    exercise = _exercises([args.exercise], args.root)[0]
    if exercise.kind != "predict":
        raise CliError(f"{exercise.id} is a {exercise.kind} exercise, not predict-then-run; "
                       f"check it with:  python -m graders check {exercise.id}")
    from graders.grading import GraderUnavailable, load_predict
    try:
        predict = load_predict()
    except GraderUnavailable as err:
        raise CliError(str(err)) from None
    return int(predict.predict(exercise, args.choice, args.again))


def cmd_hint(args: argparse.Namespace) -> int:
    """The next step of the feedback ladder (graders/properties/ladder.py), recorded."""
    from graders import learner
    from graders.properties.ladder import TOP, advance, step_reached
    exercise = _one_exercise(args.exercise, args.root)
    if exercise.kind == "predict":
        _say(f"Hint for {exercise.id}: {exercise.hint}")
        _say("That is the only hint of a predict-then-run exercise: commit a prediction, then "
             "run the check; the explanation comes with the outcome.")
        return EXIT_OK
    before = step_reached(exercise.id)
    reached = advance(exercise.id)
    _say(f"{exercise.id}, hint step {reached} of {TOP}"
         + (" (the last one, shown again)" if reached == before else "") + ":")
    if reached == 1:
        _say(f"Hint: {exercise.hint}")
        _say(f"\nAsk again for the likely misconception:  python -m graders hint "
             f"{exercise.id}")
        return EXIT_OK
    digest = learner.file_digest(exercise.path)
    result = _grade(exercise, None, args.time_limit)
    learner.remember(exercise, result, None, args.time_limit, digest)
    if result.passed:
        _say("Your file passes every check already: no more help needed.")
        return EXIT_OK
    found = result.extra_data.get("misconceptions") or []
    if reached == 2:
        _say(f"Likely misconception: {found[0]}" if found else
             "No known misconception matches the failures; read the smallest counterexample "
             "in the report (pytest -k " + exercise.id + ") once more.")
        _say(f"\nAsk again for a worked check on one input:  python -m graders hint "
             f"{exercise.id}")
        return EXIT_OK
    worked = [part for part in result.message.split("\n\n") if part.startswith("Worked check")]
    _say(worked[0] if worked else "No worked check could be made: the function does not "
         "return a tensor for the worked input; see the report.")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from graders import learner
    from graders.experiment import TARGETS, run_with_your_code
    exercise = _one_exercise(args.exercise, args.root)
    if exercise.function not in TARGETS:
        raise CliError(f"{exercise.id} has no toy run: `run` is for the code exercises "
                       f"(their functions: {', '.join(sorted(TARGETS))})")
    if args.impl is not None and not Path(args.impl).is_file():
        raise CliError(f"--impl {args.impl}: no such file")
    path = Path(args.impl) if args.impl else exercise.path
    # what the checks say of the same file, to set beside what the toy shows
    checks = learner.cached(exercise, path, args.time_limit)
    if checks is None:
        digest = learner.file_digest(path)
        result = _grade(exercise, args.impl, args.time_limit)
        learner.remember(exercise, result, path, args.time_limit, digest)
        checks = learner.slim(result)
    return run_with_your_code(exercise, Path(args.impl) if args.impl else None, checks=checks)


def cmd_watch(args: argparse.Namespace) -> int:
    """Regrade the exercise file that was saved, as rustlings' watch mode does, until Ctrl-C."""
    from graders import learner
    from graders.terminal import report_text
    try:
        entries = [e for e in learner.chapter_exercises(args.root)
                   if e.missing or e.exercise.kind != "predict"]
    except MetadataError as err:
        raise CliError(str(err)) from None
    if args.exercise is not None:
        wanted = _missing(args.exercise, args.root)
        if wanted is None:
            exercise = _exercises([args.exercise], args.root)[0]
            if exercise.kind == "predict":
                raise CliError(f"{exercise.id} is predict-then-run: there is no file to edit. "
                               f"Commit a prediction:  python -m graders predict {exercise.id}")
            wanted = next(e for e in entries if e.id == exercise.id)
        entries = [wanted]
    if not entries:
        raise CliError(f"no code exercises to watch under {args.root / 'exercises'}")

    def regrade(entry: learner.ChapterEntry) -> None:
        stamp = time.strftime("%H:%M:%S")
        if entry.missing:
            _say(f"\n--- {stamp}  {learner.missing_text(args.root, entry)}")
            return
        exercise = entry.exercise
        _say(f"\n--- {stamp}  grading {exercise.id} ({exercise.relpath()}) ...")
        digest = learner.file_digest(exercise.path)
        result = _grade(exercise, None, args.time_limit)
        learner.remember(exercise, result, None, args.time_limit, digest)
        print(report_text(result), flush=True)
        if result.passed:
            rows = learner.rows_for(args.root, lambda e: _grade(e, None, args.time_limit),
                                    args.time_limit, {exercise.id: result})
            _say(learner.closing_text(args.root, exercise, rows))
        sys.stdout.flush()

    shown = ", ".join(e.exercise.relpath() if e.exercise else f"{e.id} ({e.file}, missing)"
                      for e in entries)
    _say(f"Watching {shown}.\nSave the file to grade it again; Ctrl-C stops.")
    sys.stdout.flush()
    try:
        learner.watch(args.root, entries, regrade, interval=args.interval,
                      first=args.exercise is not None)
    except KeyboardInterrupt:
        _say("\nStopped watching.")
    return EXIT_OK


def cmd_promote(args: argparse.Namespace) -> int:
    from graders.instructor.promote import PromoteError, promote, undo
    try:
        if args.undo:
            if args.seeds is not None:
                raise CliError("--seeds applies to a promotion, not to --undo")
            return undo(args.exercise, args.root, dry_run=args.dry_run)
        return promote(args.exercise, args.root, dry_run=args.dry_run, seeds=args.seeds)
    except PromoteError as err:
        raise CliError(str(err)) from None
    except (OSError, MetadataError, ValueError) as err:  # nothing was moved: said plainly
        raise CliError(f"promote stopped ({type(err).__name__}: {err}); the exercise files "
                       "are as they were") from None


def cmd_grade_dir(args: argparse.Namespace) -> int:
    from graders.instructor.batch import BatchError
    from graders.instructor.grade_dir import grade_dir_command
    from graders.instructor.harness import class_folder_problem
    problem = class_folder_problem(Path(args.dir), args.root)
    if problem:
        raise CliError(problem)
    try:
        return grade_dir_command(Path(args.dir), root=args.root, json_path=args.json,
                                 csv_path=args.csv, workers=args.workers, timeout=args.timeout,
                                 time_limit=args.time_limit, no_sandbox=args.no_sandbox,
                                 gradebook_path=args.gradebook, journal_path=args.journal,
                                 resume=args.resume, roster_path=args.roster, lms=args.lms,
                                 lms_path=args.lms_csv, only=args.only, shard=args.shard)
    except BatchError as err:
        raise CliError(str(err)) from None
    except (OSError, MetadataError) as err:
        raise CliError(f"grade-dir stopped ({type(err).__name__}: {err})") from None


def cmd_draft(args: argparse.Namespace) -> int:
    # Each verb's module owns its arguments' meaning; this only dispatches.
    if args.verb == "bughunt":
        from graders.draft.bughunt import draft_bughunt
        return draft_bughunt(args)
    from graders.draft.sweep import draft_predict
    return draft_predict(args)


def cmd_autograder(args: argparse.Namespace) -> int:
    from graders.instructor.autograder import autograder_command
    return autograder_command(args)


# Subcommands: name -> (handler, help, argument setup), one @command per subcommand below.
COMMANDS: dict[str, tuple[Callable[[argparse.Namespace], int], str,
                          Callable[[argparse.ArgumentParser], None]]] = {}


def command(name: str, help: str, handler: Callable[[argparse.Namespace], int]) -> Callable:
    def register(setup: Callable[[argparse.ArgumentParser], None]) -> Callable:
        COMMANDS[name] = (handler, help, setup)
        return setup
    return register


@command("status", "one row per exercise: id, kind, state, the next command", cmd_status)
def _status_args(p: argparse.ArgumentParser) -> None:
    pass


@command("check", "grade the learner's files (or FILE in place of one); Gradescope JSON",
         cmd_check)
def _check_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercises", nargs="*", metavar="EX", help="exercise ids (default: all)")
    p.add_argument("--impl", metavar="FILE", help="grade FILE in place of the exercise's file")
    p.add_argument("--json", metavar="PATH", help="write Gradescope results.json to PATH "
                   "(- for stdout; the report then goes to stderr)")


@command("predict", "commit a prediction for a predict-then-run exercise", cmd_predict)
def _predict_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercise", metavar="EX")
    p.add_argument("choice", metavar="CHOICE", nargs="?",
                   help="your letter; without it, the question is shown")
    p.add_argument("--again", action="store_true", help="replace an earlier prediction")


@command("hint", "the next step of help for EX: its hint, the misconception, a worked check",
         cmd_hint)
def _hint_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercise", metavar="EX")


@command("run", "the ring toy with your function in the reference's place, beside the "
                "reference's numbers (not a grade)", cmd_run)
def _run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercise", metavar="EX")
    p.add_argument("--impl", metavar="FILE", help="run FILE's function instead of yours")


@command("watch", "grade EX (default: every code exercise) again each time its file is saved, "
                  "until Ctrl-C", cmd_watch)
def _watch_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercise", metavar="EX", nargs="?",
                   help="the exercise to watch (default: every code exercise's file)")
    p.add_argument("--interval", type=float, default=0.5, metavar="S",
                   help="seconds between two looks at the files (default 0.5)")


@command("promote", "the evidence gate, then an atomic move of EX to exercises/promoted/",
         cmd_promote)
def _promote_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("exercise", metavar="EX")
    p.add_argument("--dry-run", action="store_true",
                   help="gather and print the evidence; change nothing")
    p.add_argument("--undo", action="store_true",
                   help="return a promoted exercise to exercises/suggested/")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="seeds for the stability item (default 3 Hypothesis seeds; 5 "
                        "reference seeds for predict-then-run; at least 2)")


@command("grade-dir", "grade every submission folder under DIR (or DIR alone when it is one "
                      "submission), each in its own processes", cmd_grade_dir)
def _grade_dir_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--json", metavar="PATH",
                   help="write {submission: Gradescope results.json} to PATH")
    p.add_argument("--csv", metavar="PATH", help="the per-exercise summary CSV (default: "
                   "NAME-summary.csv beside --json NAME.json, else grade-dir-summary.csv in "
                   "the current folder)")
    p.add_argument("--gradebook", metavar="PATH", help="the per-learner CSV: one row per "
                   "submission, a column per exercise and the total (default: "
                   "NAME-gradebook.csv beside --json NAME.json, else grade-dir-gradebook.csv "
                   "in the current folder)")
    p.add_argument("--journal", metavar="PATH", help="where each submission's results are "
                   "appended the moment it is graded (default: NAME-journal.jsonl beside "
                   "--json NAME.json, else grade-dir-journal.jsonl in the current folder)")
    p.add_argument("--resume", action="store_true", help="take the results the journal "
                   "holds (of a run that was stopped or killed) and grade only the rest")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="submissions graded at once (default: the number of cores)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="seconds allowed for one exercise of one submission (default 30)")
    p.add_argument("--no-sandbox", action="store_true",
                   help="grade without bubblewrap (every result says so); only for a machine "
                        "where the sandbox cannot be had")
    p.add_argument("--roster", metavar="FILE", help="a CSV with the header folder,sis_id,login "
                   "(optionally name,section): each folder's learner; unknown, missing and "
                   "duplicate entries are named")
    p.add_argument("--lms", choices=LMS_FORMATS, default=None, help="also write a gradebook "
                   "that LMS imports as it is (needs --roster)")
    p.add_argument("--lms-csv", metavar="PATH", help="where --lms writes it (default: "
                   "NAME-canvas.csv beside --json NAME.json, else grade-dir-canvas.csv here)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="regrade only these submission "
                   "folders and update the class's existing results, summary and gradebooks "
                   "in place (the same --json, --journal and --roster as the class run)")
    p.add_argument("--shard", metavar="K/N", help="grade shard K of N (a stable share of the "
                   "class, by folder name); join the shards' --json files with merge")


def cmd_merge(args: argparse.Namespace) -> int:
    from graders.instructor.batch import BatchError
    from graders.instructor.merge import merge_command
    try:
        return merge_command([Path(p) for p in args.results], root=args.root,
                             json_path=args.json, csv_path=args.csv,
                             gradebook_path=args.gradebook, journal_path=args.journal,
                             lms=args.lms, lms_path=args.lms_csv)
    except BatchError as err:
        raise CliError(str(err)) from None
    except (OSError, MetadataError) as err:
        raise CliError(f"merge stopped ({type(err).__name__}: {err})") from None


@command("merge", "join the results of grade-dir --shard K/N runs into what one run over the "
                  "whole class writes", cmd_merge)
def _merge_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", nargs="+", metavar="RESULTS",
                   help="the shards' --json files, one per shard")
    p.add_argument("--json", metavar="PATH", required=True,
                   help="the class's results JSON to write")
    p.add_argument("--csv", metavar="PATH", help="the summary CSV (default: NAME-summary.csv "
                   "beside --json NAME.json)")
    p.add_argument("--gradebook", metavar="PATH", help="the per-learner CSV (default: "
                   "NAME-gradebook.csv beside --json NAME.json)")
    p.add_argument("--journal", metavar="PATH", help="the class's journal, for a later "
                   "grade-dir --only (default: NAME-journal.jsonl beside --json NAME.json)")
    p.add_argument("--lms", choices=LMS_FORMATS, default=None, help="also write that LMS's "
                   "gradebook (the shards must have been graded with --roster)")
    p.add_argument("--lms-csv", metavar="PATH", help="where --lms writes it (default: "
                   "NAME-canvas.csv beside --json NAME.json)")


@command("draft", "the exercise generator: measured candidates into exercises/suggested/",
         cmd_draft)
def _draft_args(p: argparse.ArgumentParser) -> None:
    verbs = p.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser, required=True)
    bug = verbs.add_parser("bughunt", help="bug-hunt candidates from mutants of a reference region")
    bug.add_argument("--region", default="core", metavar="NAME",
                     help="the reference region whose functions are mutated (default core)")
    bug.add_argument("--max", type=int, default=None, metavar="N",
                     help="write at most N candidates (best ranked first)")
    bug.add_argument("--dry-run", action="store_true", help="print the ranked table; write nothing")
    sweep = verbs.add_parser("predict",
                             help="predict-then-run candidates from measured knob sweeps")
    sweep.add_argument("--knob", default=None, metavar="NAME",
                       help="sweep only this knob (default: every known knob)")
    sweep.add_argument("--dry-run", action="store_true",
                       help="print the ranked table; write nothing")


@command("autograder", "write a Gradescope autograder into DIR: setup.sh, run_autograder, the "
                       "project's tracked files and DIR/autograder.zip holding them",
         cmd_autograder)
def _autograder_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR",
                   help="a new (or empty) folder to write the bundle and its zip into")


def cmd_release(args: argparse.Namespace) -> int:
    from graders.instructor.release import release_command
    return release_command(args)


def cmd_submit(args: argparse.Namespace) -> int:
    from graders.submit import submit_command
    return submit_command(args)


@command("release", "write the learner release into DIR: stubs, reference, chapter, graders; "
                    "no solutions, variants, drafts or answer keys", cmd_release)
def _release_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="a new (or empty) folder")
    p.add_argument("--git", action="store_true", help="make it a git repository of one commit")


@command("submit", "write your hand-in: a zip of your exercise files, prediction records and "
                   "runs, as the course's grader reads it", cmd_submit)
def _submit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="FILE", default=None,
                   help="the zip to write (default: z2r-submission.zip here)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m graders", description="Grade the chapter's exercises.")
    parser.add_argument("--root", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--time-limit", type=float, default=None, metavar="S",
                        help="seconds allowed for one call of a learner function (default 2)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (_, help, setup) in COMMANDS.items():
        setup(sub.add_parser(name, help=help, description=help))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not args.command:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        from graders import environment_problem
        problem = environment_problem()
        if problem:
            raise CliError(problem)
        if args.root is None and args.command in ("grade-dir", "merge"):
            # another's work is graded with the harness's own checkout, never with what the
            # current directory holds (a submitted checkout has exercises of its own)
            args.root = harness_root()
            if args.root is None:
                raise CliError(f"grade-dir grades with the course checkout these graders "
                               f"belong to, and {CODE_ROOT} is none: set {ROOT_ENV}=DIR to "
                               "the course's checkout")
            problem = root_problem(args.root)
        elif args.root is None:
            # the course checkout found for this directory (an explicit --root is taken as
            # given): a learner's own work, in their own checkout
            args.root = ROOT
            problem = root_problem(ROOT)
        if problem:
            raise CliError(problem)
        if args.time_limit is not None and not args.time_limit > 0:
            raise CliError("--time-limit must be a positive number of seconds")
        return COMMANDS[args.command][0](args)
    except CliError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_USAGE


def run(argv: list[str] | None = None) -> Any:
    """Entry for `python -m graders`."""
    from graders.terminal import end_quietly, stdout_closed
    try:
        code = main(argv)
        sys.stdout.flush()
    except BrokenPipeError:
        if not stdout_closed():  # a pipe of ours that broke, not the reader of our output
            print("error: a pipe to a helper process broke unexpectedly; run the command "
                  "again", file=sys.stderr)
            sys.exit(EXIT_USAGE)
        # `python -m graders ... | head`: the reader has what it wanted; end as a program
        # killed by SIGPIPE does (128 + 13), without a traceback
        end_quietly()
        sys.exit(141)
    # What is alive now lives until the process ends: leaving it out of the collector's last
    # passes saves ~0.4 s of CPU at exit once torch is imported (a gc.freeze(); exit handlers
    # and finalizers still run).
    import gc
    gc.freeze()
    sys.exit(code)
