"""Insists on Python floats."""

VARIANT = {"expect": "fail", "kind": "hostile", "summary": "raises TypeError for tensors",
           "killed_by": ["returns_tensor", "broadcasts"], "message": "raised TypeError",
           "misconception": "raises an error with the same values given as 0-d tensors"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    if not isinstance(beta_t, float):
        raise TypeError("schedule values must be Python floats")
    alpha_t = 1 - beta_t
    return (beta_t * acp_prev ** 0.5 * x0 + (1 - acp_prev) * alpha_t ** 0.5 * x_t) / (1 - acp_t)
