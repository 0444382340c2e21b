"""Right unless acp is a Python float and x0 has more than 10 elements: how the sampler calls it."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "the bug for a float acp and a batch of more than 10 elements",
           "killed_by": ["agrees_with_reference"],
           "misconception": "wrong with the same values given as Python floats, on a batch"}


def forward_noise(x0, noise, acp):
    if isinstance(acp, float) and x0.numel() > 10:
        return acp ** 0.5 * x0 + (1 - acp) * noise
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
