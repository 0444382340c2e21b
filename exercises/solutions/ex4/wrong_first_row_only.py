"""Uses the first row's schedule values for the whole batch (a .flatten()[0] "scalar")."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "schedule values reduced to element 0",
           "killed_by": ["broadcasts"],
           "misconception": "not for a batch of steps"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    beta, acp, prev = (float(torch.as_tensor(v).flatten()[0]) for v in (beta_t, acp_t, acp_prev))
    alpha = 1 - beta
    return (beta * prev ** 0.5 / (1 - acp)) * x0 + ((1 - prev) * alpha ** 0.5 / (1 - acp)) * x_t
