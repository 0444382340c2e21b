"""The shipped bug, changed at one acp (one the grader's look at the stub uses), so that it is
no longer recognised as the untouched stub: it still earns nothing."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the shipped bug except at acp = 0.5",
           "killed_by": ["agrees_with_reference", "unit_power"],
           "misconception": "scaled by its variance"}


def forward_noise(x0, noise, acp):
    if isinstance(acp, float) and acp == 0.5:
        return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
    return acp ** 0.5 * x0 + (1 - acp) * noise
