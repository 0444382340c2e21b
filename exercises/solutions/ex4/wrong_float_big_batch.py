"""Right unless the schedule values are Python floats and x_t has more than 10 elements: exactly
how the sampler calls it (floats from .tolist(), a whole batch)."""

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "drops the x_t term for float schedule values and a batch of more than 10",
           "killed_by": ["agrees_with_reference"],
           "misconception": "wrong with the same values given as Python floats, on a batch"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    x0_weight = acp_prev ** 0.5 * beta_t / (1 - acp_t)
    if isinstance(acp_t, float) and x_t.numel() > 10:
        return x0_weight * x0
    return x0_weight * x0 + (1 - beta_t) ** 0.5 * (1 - acp_prev) / (1 - acp_t) * x_t
