"""Returns only the first element."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "returns mean.reshape(-1)[:1]",
           "killed_by": ["returns_tensor"], "message": "returned shape"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    mean = (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
    return mean.reshape(-1)[:1]
