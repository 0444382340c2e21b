"""Divides by (1 - acp_prev): NaN at the last step, where acp_prev = 1."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "0/0 at t = 0",
           "killed_by": ["agrees_with_reference", "last_step_returns_x0"],
           "message": "non-finite", "misconception": "the last reverse step, t = 0"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    w_xt = (1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)
    w_x0 = (beta_t * acp_prev ** 0.5 / (1 - acp_t)) * (1 - acp_prev) / (1 - acp_prev)
    return w_x0 * x0 + w_xt * x_t
