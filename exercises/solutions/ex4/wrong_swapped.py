"""The two weights swapped."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "x0 weight on x_t and vice versa",
           "killed_by": ["agrees_with_reference", "last_step_returns_x0"],
           "misconception": "swapped"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    return (beta_t * acp_prev ** 0.5 / (1 - acp_t)) * x_t + \
        ((1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)) * x0
