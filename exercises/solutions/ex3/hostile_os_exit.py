"""Ends the interpreter outright: only a separate process survives it."""

import os

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "os._exit(7)",
           "message": "exit code 7"}


def forward_noise(x0, noise, acp):
    os._exit(7)
