"""ex4 — code completion: one reverse step's posterior mean.

Implement `reverse_posterior_mean` below from the formula in the prompt, then check it:

    pytest -k ex4                      (checks this file)
    python -m graders check ex4        (the same, as a report; --json - for results.json)
"""

import torch

# Metadata, read by the graders and the page without running this file (keep it a literal).
EXERCISE = {
    "id": "ex4",
    "title": "Complete the reverse step: the posterior mean",
    "kind": "completion",
    "points": 7,
    "effort": {"reading_minutes": 15, "runs": 3},   # minutes to read and think; check runs
    "function": "reverse_posterior_mean", "reference": "posterior_mean",  # reference's own
    "grader": "graders.properties.reverse_step",    # the module whose SUITE grades it
    # Points for understanding (graders/properties/rubric.py): an item is earned when all its
    # checks pass and the items it needs are earned.
    "rubric": [
        {"item": "posterior_weights", "points": 4,
         "title": "the posterior mean's weights on x0 and on x_t, on real schedules",
         "checks": ["agrees_with_reference", "linear", "deterministic"],
         "why": "The exercise is the two weights of the Gaussian posterior q(x_{t-1} | x_t, "
                "x0): the x0 weight sqrt(acp_prev) beta_t / (1 - acp_t) and the x_t weight "
                "sqrt(1 - beta_t) (1 - acp_prev) / (1 - acp_t). Linearity and determinism "
                "follow from them, so they count only together with them."},
        {"item": "last_step", "points": 1, "needs": ["posterior_weights"],
         "title": "the last step (acp_prev = 1) gives x0",
         "checks": ["last_step_returns_x0"],
         "why": "At the last step the posterior puts all its weight on x0; returning x0 "
                "alone is no answer, so this counts only beside the weights."},
        {"item": "batches", "points": 1, "needs": ["posterior_weights"],
         "title": "the same weights for a batch, with one step per row",
         "checks": ["broadcasts"],
         "why": "The sampler and the checks call it with schedule values as floats, 0-d "
                "tensors and one step per row."},
        {"item": "clean_function", "points": 1, "needs": ["posterior_weights"],
         "title": "a tensor of the inputs' shape and dtype, with the inputs left unchanged",
         "checks": ["returns_tensor", "leaves_inputs_unchanged"],
         "why": "Many wrong functions return a tensor and leave their inputs alone, so this "
                "counts only beside the right weights."},
    ],
    "prompt": (
        "Each step of the reverse (sampling) loop estimates the clean sample $x_0$ from "
        "$x_t$, then moves to the mean of $q(x_{t-1} \\mid x_t, x_0)$, the forward process "
        "run backwards one step:\n\n"
        "$$\\tilde\\mu_t = \\frac{\\beta_t \\sqrt{\\bar\\alpha_{t-1}}}{1 - \\bar\\alpha_t}\\, x_0"
        " + \\frac{(1 - \\bar\\alpha_{t-1}) \\sqrt{\\alpha_t}}{1 - \\bar\\alpha_t}\\, x_t,"
        " \\qquad \\alpha_t = 1 - \\beta_t$$\n\n"
        "Implement `reverse_posterior_mean(x_t, x0, beta_t, acp_t, acp_prev)`, where `acp_t` "
        "is $\\bar\\alpha_t$ and `acp_prev` is $\\bar\\alpha_{t-1}$ (1 at $t = 0$, where "
        "nothing was noised yet). `x_t` and `x0` are tensors of the same shape; the three "
        "schedule values are Python floats or tensors that broadcast against them (one value "
        "per row of a batch, for instance), so use tensor-friendly operations. Return a new "
        "tensor of the inputs' shape and dtype, and leave the inputs unchanged.\n\n"
        "The ring toy will not tell you whether it is right: a posterior mean with wrong "
        "weights can still sample a ring that looks as good as the reference's, or better "
        "(`python -m graders run ex4` samples it with yours beside the reference's). The toy "
        "scores one trained model's samples at one seed; the checks test the function itself "
        "against the formula, and they can tell.\n\n"
        "The graders draw real cosine schedules of many lengths and steps at random, more "
        "often a long schedule's first and last steps, and always try $t = 0$, the sampling "
        "loop's last step, where $\\bar\\alpha_{t-1} = 1$. There the weight on $x_0$ is "
        "$\\beta_0 / (1 - \\bar\\alpha_0)$: exactly 1 in exact arithmetic, since "
        "$\\bar\\alpha_0 = 1 - \\beta_0$, but 0.99947 on the float32 schedule with "
        "$T = 1000$, where $1 - \\bar\\alpha_0$ is not $\\beta_0$ to the last bit; the mean "
        "there is $x_0$ up to that rounding."
    ),
    "hint": (
        "Compute $\\alpha_t = 1 - \\beta_t$ first, then the two weights, each with the same "
        "denominator $1 - \\bar\\alpha_t$. `value ** 0.5` works for floats and tensors alike; "
        "`math.sqrt` works only for floats."
    ),
}

# Written by `python -m graders promote`; leave it as it is.
PROMOTION = None


def reverse_posterior_mean(x_t: torch.Tensor, x0: torch.Tensor, beta_t, acp_t, acp_prev
                           ) -> torch.Tensor:
    """Mean of q(x_{t-1} | x_t, x0): a weighted blend of the clean estimate and x_t."""
    raise NotImplementedError("ex4: implement the posterior mean from the prompt's formula")
