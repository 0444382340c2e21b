"""A tiny constant shift of the output."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the right sum plus 1e-4",
           "killed_by": ["agrees_with_reference", "linear"],
           "misconception": "something is added"}


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise + 1e-4
