"""Returns a reduction instead of an elementwise result."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "returns a 0-d sum",
           "killed_by": ["returns_tensor", "agrees_with_reference"], "message": "returned shape ()"}


def forward_noise(x0, noise, acp):
    return (acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise).sum()
