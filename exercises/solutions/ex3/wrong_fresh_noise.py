"""Draws its own noise instead of using the one it is given."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "torch.randn_like(x0) instead of noise",
           "killed_by": ["agrees_with_reference"],
           "misconception": "must use the noise it is given"}


def forward_noise(x0, noise, acp):
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * torch.randn_like(x0)
