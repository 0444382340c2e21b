"""The cumulative product acp_t where this step's alpha_t belongs."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "sqrt(acp_t) in the x_t weight",
           "killed_by": ["agrees_with_reference"],
           "misconception": "uses acp_t (the cumulative product)"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    return (beta_t * acp_prev ** 0.5 / (1 - acp_t)) * x0 \
        + ((1 - acp_prev) * acp_t ** 0.5 / (1 - acp_t)) * x_t
