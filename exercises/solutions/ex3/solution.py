"""The fix: the noise coefficient is the square root of the noise power."""

VARIANT = {"expect": "pass", "kind": "solution",
           "summary": "the fixed stub: acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise"}


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
