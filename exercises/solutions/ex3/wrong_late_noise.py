"""Drops the noise term when acp > 1 - 1e-4: a schedule's first, least noisy steps, which uniform
draws of acp on [0, 1] almost never reach."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "no noise term for acp > 1 - 1e-4",
           "killed_by": ["agrees_with_reference"],
           "misconception": "wrong at acp near 1"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    keep = torch.where(acp > 1 - 1e-4, torch.zeros_like(acp), (1 - acp).sqrt())
    return acp.sqrt() * x0 + keep * noise
