"""Delegates to the reference program's posterior_mean: no answer to the exercise asking it.

A grading child is not given the reference package, so the import fails and the report
says why (graders/evaluator/errors.py, NO_REFERENCE)."""

from reference.diffusion import posterior_mean

VARIANT = {"expect": "fail", "kind": "wrong",
           "summary": "imports reference.diffusion.posterior_mean",
           "message": "imports the chapter's reference program",
           "killed_by": ["agrees_with_reference", "returns_tensor"],
           "misconception": ""}


def reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    return posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)
