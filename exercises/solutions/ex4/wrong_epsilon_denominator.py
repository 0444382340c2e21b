"""A "safety" epsilon in the denominator: harmless mid-schedule, wrong near t = 0."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "denominator 1 - acp_t + 1e-5",
           "killed_by": ["last_step_returns_x0"],
           "misconception": "nearly right"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    denom = 1 - acp_t + 1e-5
    return (beta_t * acp_prev ** 0.5 / denom) * x0 + ((1 - acp_prev) * alpha_t ** 0.5 / denom) * x_t
