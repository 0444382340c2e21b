"""Clips the output to the data's range, as the sampler clips its x0 estimate."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the right sum, clamped to [-3, 3]",
           "killed_by": ["agrees_with_reference", "linear"],
           "misconception": "no clipping"}


def forward_noise(x0, noise, acp):
    return (acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise).clamp(-3.0, 3.0)
