"""Returns a NumPy array."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "returns .numpy()",
           "killed_by": ["returns_tensor"], "message": "returned ndarray"}


def forward_noise(x0, noise, acp):
    return (acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise).numpy()
