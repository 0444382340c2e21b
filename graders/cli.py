"""`python -m graders`: the entry point. It builds the parser from the subcommands registered
in graders/commands.py, the learner's (status, check, predict, hint, run, watch, submit: in
graders/cli_learner.py) first, then the instructor's (promote, grade-dir, merge, draft,
autograder, release: in graders/cli_instructor.py), and runs the one named.

Exit codes (ARCHITECTURE.md, "Contracts"): 0 every graded item passes, 1 something fails (or
is not attempted), 2 bad usage or a broken environment. Every message names what went wrong;
no command ends in a bare traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

# the learner's subcommands register here, at import, before the instructor's (build_parser)
from graders.cli_learner import EXIT_USAGE
from graders.commands import COMMANDS, CliError, Parser
from graders.metadata import CODE_ROOT, ROOT, ROOT_ENV, harness_root, root_problem


def build_parser() -> argparse.ArgumentParser:
    import graders.cli_instructor  # noqa: F401  (registers the instructor's subcommands)
    parser = Parser(prog="python -m graders", description="Grade the chapter's exercises.")
    parser.add_argument("--root", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--time-limit", type=float, default=None, metavar="S",
                        help="seconds allowed for one call of a learner function (default 2)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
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
