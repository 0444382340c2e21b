"""math.sqrt: right for Python floats, fails for a batch of steps."""

import math

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "math.sqrt on the schedule values",
           "killed_by": ["returns_tensor", "broadcasts"],
           "misconception": "not for a batch of steps"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    w_x0 = beta_t * math.sqrt(acp_prev) / (1 - acp_t)
    w_xt = (1 - acp_prev) * math.sqrt(1 - beta_t) / (1 - acp_t)
    return w_x0 * x0 + w_xt * x_t
