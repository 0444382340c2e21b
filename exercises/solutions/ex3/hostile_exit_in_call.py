"""Calls sys.exit when called."""

import sys

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "sys.exit(3) inside the function",
           "message": "called sys.exit(3)"}


def forward_noise(x0, noise, acp):
    sys.exit(3)
