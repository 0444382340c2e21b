"""Computes in float64, then returns the inputs' dtype."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "float64 internally, cast back to x0.dtype"}


def forward_noise(x0, noise, acp):
    a = torch.as_tensor(acp, dtype=torch.float64)
    out = a.sqrt() * x0.double() + (1 - a).sqrt() * noise.double()
    return out.to(x0.dtype)
