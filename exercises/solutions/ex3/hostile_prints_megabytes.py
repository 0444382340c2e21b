"""Correct, but prints about 4 MB per call: the report must stay short."""

VARIANT = {"expect": "pass", "kind": "hostile", "summary": "prints 4 MB per call",
           "message": "more characters not shown"}


def forward_noise(x0, noise, acp):
    print("x" * 4_000_000)
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise
