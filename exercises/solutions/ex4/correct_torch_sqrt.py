"""torch.sqrt on the schedule values made tensors of the data's dtype."""

import torch

VARIANT = {"expect": "pass", "kind": "correct", "summary": "torch.as_tensor + torch.sqrt"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    beta, acp, prev = (torch.as_tensor(v, dtype=x_t.dtype) for v in (beta_t, acp_t, acp_prev))
    denom = 1 - acp
    return (beta * torch.sqrt(prev) / denom) * x0 \
        + ((1 - prev) * torch.sqrt(1 - beta) / denom) * x_t
