"""`python -m graders ...`: see graders/cli.py."""

from graders.cli import run

run()
