"""Right values, computed in place into x_t and x0."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "x_t.mul_(...).add_(x0.mul_(...))",
           "killed_by": ["leaves_inputs_unchanged"],
           "misconception": "modifies its inputs in place"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    w_x0 = beta_t * acp_prev ** 0.5 / (1 - acp_t)
    w_xt = (1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)
    return x_t.mul_(w_xt).add_(x0.mul_(w_x0))
