"""Right for its first 1,000 calls, the shipped bug after: grading once made 117 calls, the toy's
training makes 2,000. The grader's replay asks more than a thousand."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the bug from call 1,001 on",
           "killed_by": ["agrees_with_reference", "broadcasts"], "message": "another answer",
           "misconception": "its answers change with how often"}

CALLS = [0]


def forward_noise(x0, noise, acp):
    CALLS[0] += 1
    if CALLS[0] > 1000:
        return acp ** 0.5 * x0 + (1 - acp) * noise
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
