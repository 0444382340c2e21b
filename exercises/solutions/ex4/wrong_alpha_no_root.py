"""alpha_t where its square root belongs."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "(1 - acp_prev) alpha_t / (1 - acp_t)",
           "killed_by": ["agrees_with_reference"],
           "misconception": "uses alpha_t = 1 - beta_t where its square root belongs"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    alpha_t = 1 - beta_t
    return (beta_t * acp_prev ** 0.5 / (1 - acp_t)) * x0 \
        + ((1 - acp_prev) * alpha_t / (1 - acp_t)) * x_t
