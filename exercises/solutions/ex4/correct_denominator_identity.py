"""The denominator rebuilt from the identity: 1 - acp_t = 1 - acp_prev (1 - beta_t)."""

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "1 - acp_prev * (1 - beta_t) in place of 1 - acp_t"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    denom = 1 - acp_prev * alpha_t
    return (beta_t * acp_prev ** 0.5 / denom) * x0 + ((1 - acp_prev) * alpha_t ** 0.5 / denom) * x_t
