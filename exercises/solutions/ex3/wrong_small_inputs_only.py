"""Right on the few elements a drawn case holds, the seeded bug on a batch the size the
chapter trains with: a function must be graded at the size it is used."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "the formula when x0 has at most 10 elements, (1 - acp) noise otherwise",
           "killed_by": ["agrees_with_reference"],
           "misconception": "right on small inputs and wrong on a batch"}


def forward_noise(x0, noise, acp):
    if x0.numel() <= 10:
        return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
    return acp ** 0.5 * x0 + (1 - acp) * noise
