"""`python -m graders`: status, check, predict, hint, run, promote, grade-dir, draft and
autograder.

Exit codes (ARCHITECTURE.md, "Contracts"): 0 every graded item passes, 1 something fails (or
is not attempted), 2 bad usage or a broken environment. Every message names what went wrong;
no command ends in a bare traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
from graders.results import ExerciseResult, gradescope_results
from reference.atomic import write_json_atomic

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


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


def cmd_status(args: argparse.Namespace) -> int:
    exercises = _exercises([], args.root)
    rows = []
    for exercise in exercises:
        if exercise.kind == "predict":
            from graders.grading import GraderUnavailable, load_predict
            try:
                state, next_step = load_predict().predict_status(exercise)
            except GraderUnavailable as err:
                state, next_step = "error", str(err)
            except Exception as err:  # its own trouble, shown in the row
                state, next_step = "error", f"{type(err).__name__}: {err}"
        else:
            result = _grade(exercise, None, args.time_limit)
            state, next_step = result.state, result.next_step
        next_step = next_step or "done"
        rows.append((exercise.id, exercise.kind, state.replace("_", " "), next_step))
    width = [max(len(r[i]) for r in rows + [("id", "kind", "state", "")]) for i in range(3)]
    print(f"{'id':<{width[0]}}  {'kind':<{width[1]}}  {'state':<{width[2]}}  next")
    for row in rows:
        print(f"{row[0]:<{width[0]}}  {row[1]:<{width[1]}}  {row[2]:<{width[2]}}  {row[3]}")
    done = sum(r[2] in ("passing", "checked") for r in rows)
    print(f"\n{done} of {len(rows)} exercises complete.")
    if any(r[2] == "error" for r in rows):
        return EXIT_USAGE
    return EXIT_OK if done == len(rows) else EXIT_FAIL


def cmd_check(args: argparse.Namespace) -> int:
    if args.impl is not None:
        if len(args.exercises) != 1:
            raise CliError("--impl FILE grades FILE in place of one exercise's file: name "
                           "exactly one exercise, e.g.  python -m graders check ex3 --impl FILE")
        if not Path(args.impl).is_file():
            raise CliError(f"--impl {args.impl}: no such file")
    exercises = _exercises(args.exercises, args.root)
    to_json = args.json is not None
    report = sys.stderr if args.json == "-" else sys.stdout
    results = []
    for exercise in exercises:
        result = _grade(exercise, args.impl, args.time_limit)
        results.append(result)
        print(result.report(), file=report)
    done = sum(r.passed for r in results)
    print(f"{done} of {len(results)} exercises complete: "
          + ", ".join(f"{r.exercise} {r.state_label}" for r in results), file=report)
    if to_json:
        data = gradescope_results(results)
        if args.json == "-":
            sys.stdout.write(json.dumps(data, indent=2, ensure_ascii=False) + "\n")
        else:
            try:
                write_json_atomic(Path(args.json), data)
            except OSError as err:
                raise CliError(f"--json {args.json}: cannot write ({err})") from None
            print(f"wrote {args.json}", file=report)
    codes = [r.exit_code for r in results]
    return EXIT_USAGE if EXIT_USAGE in codes else EXIT_FAIL if EXIT_FAIL in codes else EXIT_OK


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
    from graders.properties.ladder import TOP, advance, level
    exercise = _exercises([args.exercise], args.root)[0]
    if exercise.kind == "predict":
        print(f"Hint for {exercise.id}: {exercise.hint}")
        print("That is the only hint of a predict-then-run exercise: commit a prediction, then "
              "run the check; the explanation comes with the outcome.")
        return EXIT_OK
    before = level(exercise.id)
    reached = advance(exercise.id)
    print(f"{exercise.id}, hint step {reached} of {TOP}"
          + (" (the last one, shown again)" if reached == before else "") + ":")
    if reached == 1:
        print(f"Hint: {exercise.hint}")
        print(f"\nAsk again for the likely misconception:  python -m graders hint "
              f"{exercise.id}")
        return EXIT_OK
    result = _grade(exercise, None, args.time_limit)
    if result.passed:
        print("Your file passes every check already: no more help needed.")
        return EXIT_OK
    found = result.extra_data.get("misconceptions") or []
    if reached == 2:
        print(f"Likely misconception: {found[0]}" if found else
              "No known misconception matches the failures; read the smallest counterexample "
              "in the report (pytest -k " + exercise.id + ") once more.")
        print(f"\nAsk again for a worked check on one input:  python -m graders hint "
              f"{exercise.id}")
        return EXIT_OK
    worked = [part for part in result.message.split("\n\n") if part.startswith("Worked check")]
    print(worked[0] if worked else "No worked check could be made: the function does not "
          "return a tensor for the worked input; see the report.")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from graders.run_toy import TARGETS, run_with_your_code
    exercise = _exercises([args.exercise], args.root)[0]
    if exercise.function not in TARGETS:
        raise CliError(f"{exercise.id} has no toy run: `run` is for the code exercises "
                       f"(their functions: {', '.join(sorted(TARGETS))})")
    if args.impl is not None and not Path(args.impl).is_file():
        raise CliError(f"--impl {args.impl}: no such file")
    return run_with_your_code(exercise, Path(args.impl) if args.impl else None)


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
    from graders.instructor.batch import BatchError, grade_dir_command
    from graders.instructor.harness import class_folder_problem
    problem = class_folder_problem(Path(args.dir), args.root)
    if problem:
        raise CliError(problem)
    try:
        return grade_dir_command(Path(args.dir), root=args.root, json_path=args.json,
                                 csv_path=args.csv, workers=args.workers, timeout=args.timeout,
                                 time_limit=args.time_limit, no_sandbox=args.no_sandbox,
                                 gradebook_path=args.gradebook, journal_path=args.journal,
                                 resume=args.resume)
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
        if args.root is None and args.command == "grade-dir":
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
    code = main(argv)
    # What is alive now lives until the process ends: leaving it out of the collector's last
    # passes saves ~0.4 s of CPU at exit once torch is imported (a gc.freeze(); exit handlers
    # and finalizers still run).
    import gc
    gc.freeze()
    sys.exit(code)
