"""Right values, but computed in place: the caller's x0 and noise are overwritten."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "x0.mul_(...).add_(noise.mul_(...))",
           "killed_by": ["leaves_inputs_unchanged"],
           "misconception": "modifies its inputs in place"}


def forward_noise(x0, noise, acp):
    return x0.mul_(acp ** 0.5).add_(noise.mul_((1 - acp) ** 0.5))
