"""The deterministic DDIM update (eta = 0) instead of the DDPM posterior mean."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "sqrt(acp_prev) x0 + sqrt(1 - acp_prev) eps, eps from (x_t, x0)",
           "killed_by": ["agrees_with_reference"],
           "misconception": "DDIM"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    eps = (x_t - acp_t ** 0.5 * x0) / (1 - acp_t) ** 0.5
    return acp_prev ** 0.5 * x0 + (1 - acp_prev) ** 0.5 * eps
