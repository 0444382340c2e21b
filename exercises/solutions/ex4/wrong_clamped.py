"""Clips the mean to [-3, 3], as the sampler clips x0_hat."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the right mean, clamped to [-3, 3]",
           "killed_by": ["agrees_with_reference", "linear"],
           "misconception": "not clipped"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    mean = (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
    return mean.clamp(-3.0, 3.0)
