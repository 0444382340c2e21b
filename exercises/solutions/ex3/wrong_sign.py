"""Subtracts the noise."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "sqrt(acp) x0 - sqrt(1 - acp) noise",
           "killed_by": ["agrees_with_reference", "endpoints"],
           "misconception": "wrong sign"}


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 - (1 - acp) ** 0.5 * noise
