"""Defines the function under another name."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "def forward_nosie(...)",
           "message": "defines no function forward_noise"}


def forward_nosie(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
