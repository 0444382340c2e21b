"""Computes in float64, then returns the inputs' dtype."""

import torch

VARIANT = {"expect": "pass", "kind": "correct", "summary": "float64 internally, cast back"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    beta, acp, prev = (torch.as_tensor(v, dtype=torch.float64) for v in (beta_t, acp_t, acp_prev))
    mean = (beta * prev.sqrt() * x0.double() + (1 - prev) * (1 - beta).sqrt() * x_t.double()) \
        / (1 - acp)
    return mean.to(x_t.dtype)
