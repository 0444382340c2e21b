"""Swaps the two coefficients."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "sqrt(1 - acp) x0 + sqrt(acp) noise",
           "killed_by": ["agrees_with_reference", "endpoints"],
           "misconception": "coefficients are swapped"}


def forward_noise(x0, noise, acp):
    return (1 - acp) ** 0.5 * x0 + acp ** 0.5 * noise
