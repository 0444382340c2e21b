"""The command line's registry: the subcommands of `python -m graders` (graders/cli_learner.py,
the learner's; graders/cli_instructor.py, the instructor's; graders/cli.py builds the parser),
each registered with @command, and the one error every command reports bad usage with."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable


class CliError(Exception):
    """Bad usage or a broken environment: printed as `error: ...`, exit 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own exit code is 2 as well
        self.print_usage(sys.stderr)
        raise CliError(f"{message} (see {self.prog} --help)")


# Subcommands: name -> (handler, help, argument setup), one @command per subcommand.
COMMANDS: dict[str, tuple[Callable[[argparse.Namespace], int], str,
                          Callable[[argparse.ArgumentParser], None]]] = {}


def command(name: str, help: str, handler: Callable[[argparse.Namespace], int]) -> Callable:
    def register(setup: Callable[[argparse.ArgumentParser], None]) -> Callable:
        COMMANDS[name] = (handler, help, setup)
        return setup
    return register

