"""A trivial answer: zeros of the inputs' shape and dtype (a clean function, and no answer)."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "torch.zeros_like(x0)",
           "killed_by": ["agrees_with_reference", "last_step_returns_x0"],
           "misconception": "your mean we"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    return torch.zeros_like(x0)
