"""Raises an ordinary exception."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "raise ValueError",
           "message": "raised ValueError: acp must be a float"}


def forward_noise(x0, noise, acp):
    raise ValueError("acp must be a float")
