"""Imports a module that does not exist."""

import einops_not_installed  # noqa: F401

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "import of a missing module",
           "message": "ModuleNotFoundError"}


def forward_noise(x0, noise, acp):
    return x0
