"""The instructor's subcommands of `python -m graders`: promote, grade-dir, merge, draft,
autograder and release (graders/cli_learner.py has the learner's, graders/cli.py the entry
point). Each handler imports its module when it runs: a learner's command never loads the
instructor's code."""

from __future__ import annotations

import argparse
from pathlib import Path

from graders.commands import CliError, Parser, command
from graders.metadata import MetadataError

LMS_FORMATS = ("canvas",)   # graders.instructor.gradebook writes each (not imported here)



def cmd_promote(args: argparse.Namespace) -> int:
    from graders.authoring.promote import PromoteError, promote, undo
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
        from graders.authoring.draft.bughunt import draft_bughunt
        return draft_bughunt(args)
    from graders.authoring.draft.sweep import draft_predict
    return draft_predict(args)


def cmd_autograder(args: argparse.Namespace) -> int:
    from graders.authoring.bundle import autograder_command
    return autograder_command(args)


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
    verbs = p.add_subparsers(dest="verb", metavar="VERB", parser_class=Parser, required=True)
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
    from graders.authoring.release import release_command
    return release_command(args)


@command("release", "write the learner release into DIR: stubs, reference, chapter, graders; "
                    "no solutions, variants, drafts or answer keys", cmd_release)
def _release_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="a new (or empty) folder")
    p.add_argument("--git", action="store_true", help="make it a git repository of one commit")

