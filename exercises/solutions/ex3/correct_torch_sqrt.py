"""torch.sqrt on acp turned into a tensor of the data's dtype, instead of ** 0.5."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "torch.sqrt of torch.as_tensor(acp, dtype=x0.dtype)"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    return torch.sqrt(acp) * x0 + torch.sqrt(1 - acp) * noise
