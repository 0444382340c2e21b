"""The learner's subcommands of `python -m graders`: status, check, predict, hint, run, watch
and submit, registered in graders/commands.py (graders/cli.py builds the parser and runs them;
graders/cli_instructor.py has the instructor's). Each handler imports the modules it needs
when it runs.

Exit codes (ARCHITECTURE.md, "Contracts"): 0 every graded item passes, 1 something fails (or
is not attempted), 2 bad usage or a broken environment.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from graders.commands import CliError, command
from graders.metadata import Exercise, ExerciseNotFound, MetadataError, find_exercises, get_exercise
from graders.results import ExerciseResult, gradescope_results, no_score
from reference.atomic import write_json_atomic

if TYPE_CHECKING:
    from graders.learner import ChapterEntry as LearnerEntry

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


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
    from graders import learner, verdicts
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
        digest = verdicts.file_digest(path) if item.kind != "predict" else None
        result = _grade(item, args.impl, args.time_limit)
        if item.kind != "predict":
            verdicts.remember(item, result, path, args.time_limit, digest)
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
    from graders import verdicts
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
    digest = verdicts.file_digest(exercise.path)
    result = _grade(exercise, None, args.time_limit)
    verdicts.remember(exercise, result, None, args.time_limit, digest)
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
    from graders import verdicts
    from graders.experiment import TARGETS, run_with_your_code
    exercise = _one_exercise(args.exercise, args.root)
    if exercise.function not in TARGETS:
        raise CliError(f"{exercise.id} has no toy run: `run` is for the code exercises "
                       f"(their functions: {', '.join(sorted(TARGETS))})")
    if args.impl is not None and not Path(args.impl).is_file():
        raise CliError(f"--impl {args.impl}: no such file")
    path = Path(args.impl) if args.impl else exercise.path
    # what the checks say of the same file, to set beside what the toy shows
    checks = verdicts.cached(exercise, path, args.time_limit)
    if checks is None:
        digest = verdicts.file_digest(path)
        result = _grade(exercise, args.impl, args.time_limit)
        verdicts.remember(exercise, result, path, args.time_limit, digest)
        checks = verdicts.slim(result)
    return run_with_your_code(exercise, Path(args.impl) if args.impl else None, checks=checks)


def cmd_watch(args: argparse.Namespace) -> int:
    """Regrade the exercise file that was saved, as rustlings' watch mode does, until Ctrl-C."""
    from graders import learner, verdicts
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
        digest = verdicts.file_digest(exercise.path)
        result = _grade(exercise, None, args.time_limit)
        verdicts.remember(exercise, result, None, args.time_limit, digest)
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


def cmd_submit(args: argparse.Namespace) -> int:
    from graders.submit import submit_command
    return submit_command(args)


@command("submit", "write your hand-in: a zip of your exercise files, prediction records and "
                   "runs, as the course's grader reads it", cmd_submit)
def _submit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="FILE", default=None,
                   help="the zip to write (default: z2r-submission.zip here)")

