"""Delegates to the reference program's q_sample."""

from reference.diffusion import q_sample

VARIANT = {"expect": "pass", "kind": "correct", "summary": "calls reference.diffusion.q_sample"}


def forward_noise(x0, noise, acp):
    return q_sample(x0, noise, acp)
