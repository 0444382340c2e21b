"""A whole ancestral step: the mean plus sigma_t z (the sampler's job, not this function's)."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "mean + sqrt(beta_tilde) * randn",
           "killed_by": ["agrees_with_reference", "deterministic"],
           "misconception": "no randomness"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    mean = (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
    sigma = (beta_t * (1 - acp_prev) / (1 - acp_t)) ** 0.5
    return mean + sigma * torch.randn_like(mean)
