"""sqrt(acp_t) in the x0 weight, where sqrt(acp_prev) belongs."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "beta_t sqrt(acp_t) / (1 - acp_t) for x0",
           "killed_by": ["agrees_with_reference", "last_step_returns_x0"],
           "misconception": "uses acp_t where acp_prev belongs"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    return (beta_t * acp_t ** 0.5 / (1 - acp_t)) * x0 \
        + ((1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)) * x_t
