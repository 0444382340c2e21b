"""Divides by 1 - acp_prev instead of 1 - acp_t."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "denominator 1 - acp_prev (+ tiny)",
           "killed_by": ["agrees_with_reference"],
           "misconception": "divides by 1 - acp_prev"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    denom = 1 - acp_prev + 1e-12  # a learner's guard: acp_prev is 1 at the last step
    return (beta_t * acp_prev ** 0.5 / denom) * x0 + ((1 - acp_prev) * alpha_t ** 0.5 / denom) * x_t
