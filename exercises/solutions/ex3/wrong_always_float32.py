"""Right values, but always returns float32 (a float64 caller gets the wrong dtype)."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the right sum, .float()",
           "killed_by": ["returns_tensor", "agrees_with_reference"],
           "misconception": "returns float32 for float64 inputs"}


def forward_noise(x0, noise, acp):
    return (acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise).float()
