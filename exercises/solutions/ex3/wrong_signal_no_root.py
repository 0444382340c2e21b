"""Fixes the noise term but breaks the signal term."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "acp x0 + sqrt(1 - acp) noise",
           "killed_by": ["agrees_with_reference", "unit_power"],
           "misconception": "only the noise coefficient carried the bug"}


def forward_noise(x0, noise, acp):
    return acp * x0 + (1 - acp) ** 0.5 * noise
