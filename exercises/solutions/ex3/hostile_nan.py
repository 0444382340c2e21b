"""Returns NaN."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "x0 * nan",
           "killed_by": ["returns_tensor"], "message": "non-finite value",
           "misconception": "returns nan for finite inputs"}


def forward_noise(x0, noise, acp):
    return x0 * float("nan")
