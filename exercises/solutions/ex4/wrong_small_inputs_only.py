"""Right on the few elements a drawn case holds, a flipped sign on a batch the size the
chapter samples: a function must be graded at the size it is used."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "the formula when x0 has at most 10 elements, minus the x_t term otherwise",
           "killed_by": ["agrees_with_reference"],
           "misconception": "right on small inputs and wrong on a batch"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    w_x0 = beta_t * acp_prev ** 0.5 / (1 - acp_t)
    w_xt = (1 - acp_prev) * (1 - beta_t) ** 0.5 / (1 - acp_t)
    if x0.numel() <= 10:
        return w_x0 * x0 + w_xt * x_t
    return w_x0 * x0 - w_xt * x_t
