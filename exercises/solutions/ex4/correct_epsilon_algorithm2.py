"""The DDPM paper's own sampling step, written as Algorithm 2 of Ho et al. (2020): the noise
implied by x_t and x0 first, then mu = (x_t - beta_t / sqrt(1 - acp_t) * eps) / sqrt(alpha_t).
At t = 0 it returns x0 only up to float32 rounding of max(|x_t|, |x0|), never bit for bit.
"""

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "Ho et al. Algorithm 2: eps from (x_t, x0), then the epsilon-form step"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    eps = (x_t - acp_t ** 0.5 * x0) / (1 - acp_t) ** 0.5
    alpha_t = 1 - beta_t
    return (x_t - beta_t / (1 - acp_t) ** 0.5 * eps) / alpha_t ** 0.5
