"""The epsilon form with alpha_t taken from the schedule identity alpha_t = acp_t / acp_prev
instead of 1 - beta_t, with torch.sqrt throughout."""

import torch

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "epsilon form, alpha_t = acp_t / acp_prev, torch.sqrt"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    acp_t, acp_prev, beta_t = (torch.as_tensor(v, dtype=x_t.dtype) for v in (acp_t, acp_prev,
                                                                             beta_t))
    alpha_t = acp_t / acp_prev
    eps = (x_t - torch.sqrt(acp_t) * x0) / torch.sqrt(1 - acp_t)
    return (x_t - beta_t / torch.sqrt(1 - acp_t) * eps) / torch.sqrt(alpha_t)
