"""Drops a parameter."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "def forward_noise(x0, acp)",
           "message": "cannot be called as forward_noise(x0, noise, acp)"}


def forward_noise(x0, acp):
    return acp ** 0.5 * x0
