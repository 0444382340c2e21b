"""1 - acp_t clamped at 5e-4 (with t = 0 special-cased): harmless on short schedules, 83 % off at
T = 1000, t = 1, where 1 - acp_t is far smaller."""

import torch

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "max(1 - acp_t, 5e-4) as the denominator, except at the last step",
           "killed_by": ["agrees_with_reference"],
           "misconception": "the first steps of a long schedule"}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    acp_prev = torch.as_tensor(acp_prev, dtype=x0.dtype)
    one_minus = torch.as_tensor(1 - acp_t, dtype=x0.dtype)
    denominator = torch.where(acp_prev >= 1, one_minus, one_minus.clamp_min(5e-4))
    return (acp_prev.sqrt() * beta_t * x0 + (1 - beta_t) ** 0.5 * (1 - acp_prev) * x_t) \
        / denominator
