"""Square roots taken in log space: exp(log(p) / 2)."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "coefficients exp(0.5 log acp) and exp(0.5 log1p(-acp))"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    return torch.exp(0.5 * torch.log(acp)) * x0 + torch.exp(0.5 * torch.log1p(-acp)) * noise
