"""Interpolates with the signal coefficient: 1 - sqrt(acp) for the noise."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "sqrt(acp) x0 + (1 - sqrt(acp)) noise",
           "killed_by": ["agrees_with_reference", "unit_power"],
           "misconception": "the noise coefficient must keep"}


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp ** 0.5) * noise
