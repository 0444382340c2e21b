"""alpha_t read off the schedule identity acp_t = acp_prev * alpha_t, instead of 1 - beta_t."""

VARIANT = {"expect": "pass", "kind": "correct", "summary": "alpha_t = acp_t / acp_prev"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = acp_t / acp_prev
    return (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
