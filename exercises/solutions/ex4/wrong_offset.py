"""The right mean plus a small constant."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "the right mean + 1e-4",
           "killed_by": ["agrees_with_reference", "linear"],
           "misconception": "something is added"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    mean = (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
    return mean + 1e-4
