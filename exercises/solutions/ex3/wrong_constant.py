"""A trivial answer: zeros of the input's shape and dtype (a clean function, and no answer)."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "torch.zeros_like(x0)",
           "killed_by": ["agrees_with_reference", "endpoints"],
           "misconception": "neither coefficient is right"}


def forward_noise(x0, noise, acp):
    return torch.zeros_like(x0)
