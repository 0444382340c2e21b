"""acp_prev where its square root belongs."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "beta_t acp_prev / (1 - acp_t) for x0",
           "killed_by": ["agrees_with_reference"],
           "misconception": "uses acp_prev where its square root belongs"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    return (beta_t * acp_prev / (1 - acp_t)) * x0 \
        + ((1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)) * x_t
