"""Both alpha_t and beta_t rebuilt from the cumulative products (alpha_t = acp_t / acp_prev,
beta_t = 1 - alpha_t), ignoring the beta_t it is given: equal on real schedules up to the
schedule's float32 residual, which the tolerance allows for."""

VARIANT = {"expect": "pass", "kind": "correct",
           "summary": "alpha_t and beta_t recomputed from acp_t / acp_prev"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = acp_t / acp_prev
    beta = 1 - alpha_t
    return (beta * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
