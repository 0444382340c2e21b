"""The two coefficients as the cosine and sine of one angle (they are, since their squares
sum to 1)."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "theta = atan2(sqrt(1 - acp), sqrt(acp)); x0 cos(theta) + noise sin(theta)"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    theta = torch.atan2((1 - acp).sqrt(), acp.sqrt())
    return torch.cos(theta) * x0 + torch.sin(theta) * noise
