"""Drops the signal term when acp < 1e-4: a long schedule's noisiest steps, which uniform draws
of acp on [0, 1] almost never reach."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "no signal term for acp < 1e-4",
           "killed_by": ["agrees_with_reference"],
           "misconception": "wrong at acp near 0"}


def forward_noise(x0, noise, acp):
    acp = torch.as_tensor(acp, dtype=x0.dtype)
    signal = torch.where(acp < 1e-4, torch.zeros_like(acp), acp.sqrt())
    return signal * x0 + (1 - acp).sqrt() * noise
