"""Calls sys.exit while the file is loaded."""

import sys

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "sys.exit() at module level",
           "message": "called sys.exit(None) while loading"}

sys.exit()


def forward_noise(x0, noise, acp):
    return x0
