"""Wrong on its first call only: once, the first call was a probe whose answer was discarded."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the shipped bug on the first call only",
           "killed_by": ["agrees_with_reference"],
           "misconception": "its answers change with how often"}

CALLS = [0]


def forward_noise(x0, noise, acp):
    CALLS[0] += 1
    if CALLS[0] == 1:
        return acp ** 0.5 * x0 + (1 - acp) * noise
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
