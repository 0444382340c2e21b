"""Wrong on its first call only: once, the first call was a probe whose answer was discarded."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "returns x0 on the first call only",
           "killed_by": ["agrees_with_reference"],
           "misconception": "its answers change with how often"}

CALLS = [0]


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    CALLS[0] += 1
    if CALLS[0] == 1:
        return x0.clone()
    return (acp_prev ** 0.5 * beta_t * x0 + (1 - beta_t) ** 0.5 * (1 - acp_prev) * x_t) \
        / (1 - acp_t)
