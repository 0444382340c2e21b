"""The same weighted sum written with tensor methods, out of place."""

VARIANT = {"expect": "pass", "kind": "correct", "summary": "x0.mul(...).add(noise.mul(...))"}


def forward_noise(x0, noise, acp):
    return x0.mul(acp ** 0.5).add(noise.mul((1 - acp) ** 0.5))
