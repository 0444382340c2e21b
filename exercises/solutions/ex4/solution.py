"""The formula of the prompt, written directly."""

VARIANT = {"expect": "pass", "kind": "solution", "summary": "the prompt's formula with ** 0.5"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    w_x0 = beta_t * acp_prev ** 0.5 / (1 - acp_t)
    w_xt = (1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)
    return w_x0 * x0 + w_xt * x_t
