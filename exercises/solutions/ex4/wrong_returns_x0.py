"""Returns the clean estimate itself (right only at the last step)."""

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "return x0.clone()",
           "killed_by": ["agrees_with_reference"],
           "misconception": "returns x0 unchanged"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    return x0.clone()
