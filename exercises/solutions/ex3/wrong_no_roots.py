"""Uses the powers as coefficients: no square roots at all (a lerp)."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "acp x0 + (1 - acp) noise",
           "killed_by": ["agrees_with_reference", "unit_power"],
           "misconception": "powers sum to 0.5"}


def forward_noise(x0, noise, acp):
    return acp * x0 + (1 - acp) * noise
