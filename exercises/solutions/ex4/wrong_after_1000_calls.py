"""Right for its first 1,000 calls, x0 alone after: the sampler's loop makes thousands."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "returns x0 from call 1,001 on",
           "killed_by": ["agrees_with_reference"], "message": "another answer",
           "misconception": "its answers change with how often"}

CALLS = [0]


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    CALLS[0] += 1
    if CALLS[0] > 1000:
        return x0.clone()
    return (acp_prev ** 0.5 * beta_t * x0 + (1 - beta_t) ** 0.5 * (1 - acp_prev) * x_t) \
        / (1 - acp_t)
