"""Delegates to the reference program's posterior_mean."""

from reference.diffusion import posterior_mean

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "calls reference.diffusion.posterior_mean"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    return posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)
