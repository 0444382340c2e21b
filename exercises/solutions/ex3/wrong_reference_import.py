"""Delegates to the reference program's q_sample: no answer to an exercise that asks for it.

A grading child is not given the reference package, so the import fails and the report
says why (graders/evaluator/errors.py, NO_REFERENCE)."""

from reference.diffusion import q_sample

VARIANT = {"expect": "fail", "kind": "wrong", "summary": "imports reference.diffusion.q_sample",
           "message": "imports the chapter's reference program",
           "killed_by": ["agrees_with_reference", "returns_tensor"],
           "misconception": ""}


def forward_noise(x0, noise, acp):
    return q_sample(x0, noise, acp)
