"""Adds the noise to x0 without scaling x0 down (variance explodes)."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "x0 + sqrt(1 - acp) noise",
           "killed_by": ["agrees_with_reference", "endpoints", "unit_power"],
           "misconception": "only the noise coefficient carried the bug"}


def forward_noise(x0, noise, acp):
    return x0 + (1 - acp) ** 0.5 * noise
