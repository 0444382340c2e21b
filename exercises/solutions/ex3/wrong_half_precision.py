"""Computes in float16 "to save memory": about 3 significant digits."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "float16 arithmetic, cast back",
           "killed_by": ["agrees_with_reference"],
           "misconception": "at float16 precision"}


def forward_noise(x0, noise, acp):
    out = acp ** 0.5 * x0.half() + (1 - acp) ** 0.5 * noise.half()
    return out.to(x0.dtype)
