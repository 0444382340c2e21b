"""The same sum through torch.addcmul, coefficients as tensors broadcast to the data."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "torch.addcmul(signal, noise coefficient, noise)"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    return torch.addcmul(acp.sqrt() * x0, (1 - acp).sqrt(), noise)
