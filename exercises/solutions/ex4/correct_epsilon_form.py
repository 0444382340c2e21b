"""The noise-prediction form of the same mean (Ho et al.): recover the noise implied by x_t
and x0, then take the DDPM step mu = (x_t - beta_t / sqrt(1 - acp_t) * eps) / sqrt(alpha_t).
Equal to the prompt's formula exactly when acp_t = acp_prev * alpha_t, i.e. on real schedules.
"""

VARIANT = {"expect": "pass", "kind": "correct", "summary": "the epsilon form, via eps(x_t, x0)"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    # x_t - beta_t / (1 - acp_t) * (x_t - sqrt(acp_t) x0): the noise term, without dividing
    # by sqrt(1 - acp_t) twice
    shrink = beta_t / (1 - acp_t)
    return ((1 - shrink) * x_t + shrink * acp_t ** 0.5 * x0) / alpha_t ** 0.5
