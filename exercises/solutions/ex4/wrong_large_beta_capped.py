"""beta_t capped at 0.9 "for stability": right at every step but a schedule's last ones, where
the cosine schedule's beta_t reaches 0.999."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "min(beta_t, 0.9) in both weights",
           "killed_by": ["agrees_with_reference"],
           "misconception": "the last steps of a schedule"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    beta_t = torch.as_tensor(beta_t, dtype=x0.dtype).clamp(max=0.9)
    return (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * (1 - beta_t) ** 0.5 * x_t) \
        / (1 - acp_t)
