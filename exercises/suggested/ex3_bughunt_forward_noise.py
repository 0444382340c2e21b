"""ex3 — bug hunt: the forward noising step.

`forward_noise` below is the chapter's one-shot forward process with exactly one wrong
coefficient. It runs, it keeps the shape, and a model trained with it still sees its loss go
down. Find the bug, but first write one sentence in WHY_LOSS_FALLS.

    pytest -k ex3                      (checks this file; run it before and after your fix)
    python -m graders check ex3        (the same, as a report; --json - for results.json)
"""

import torch

# Metadata, read by the graders and the page without running this file (keep it a literal).
EXERCISE = {
    "id": "ex3",
    "title": "Bug hunt: the forward noising step",
    "kind": "bughunt",
    "points": 6,
    "effort": {"reading_minutes": 12, "runs": 3},   # minutes to read and think; check runs
    "function": "forward_noise", "reference": "q_sample",   # the reference's own name
    "grader": "graders.properties.forward_noise",   # the module whose SUITE grades it
    # Points for understanding (graders/properties/rubric.py): an item is earned when all its
    # checks pass and the items it needs are earned.
    "rubric": [
        {"item": "forward_process", "points": 4,
         "title": "the forward process: both coefficients right, for one acp at a time",
         "checks": ["agrees_with_reference", "endpoints", "unit_power", "linear"],
         "why": "The fix is knowing what the noise must be scaled by so that x_t has the "
                "variance the denoiser's target and the sampler assume at every step. The "
                "endpoints, unit power and linearity follow from the right formula, so they "
                "count only together with it."},
        {"item": "batches", "points": 1, "needs": ["forward_process"],
         "title": "the same formula for a batch, with acp given per row",
         "checks": ["broadcasts"],
         "why": "Training calls forward_noise with one acp per row of a 256-row batch: a "
                "formula right for one float and wrong for a batch trains a wrong model."},
        {"item": "clean_function", "points": 1, "needs": ["forward_process"],
         "title": "a tensor of the input's shape and dtype, with the inputs left unchanged",
         "checks": ["returns_tensor", "leaves_inputs_unchanged"],
         "why": "Many wrong functions return a tensor and leave their inputs alone, so this "
                "counts only beside a right formula."},
    ],
    "prompt": (
        "`forward_noise(x0, noise, acp)` noises clean data `x0` straight to step t in one "
        "shot, given the noise and $\\bar\\alpha_t$ (`acp`, a Python float or a tensor that "
        "broadcasts against `x0`). Exactly one coefficient in it is wrong. Nothing crashes: "
        "the output has the right shape, training runs, the training loss still falls "
        "steadily, and on the ring toy the samples can even look right (`python -m graders "
        "run ex3` shows them beside the reference's). The forward process is wrong all the "
        "same, and its properties say how.\n\n"
        "1. **Before you change any code**, write one sentence in `WHY_LOSS_FALLS`: why does "
        "the loss keep falling with the bug in place? (Think about what the denoiser is asked "
        "to predict, and from what.)\n"
        "2. Run `pytest -k ex3` and read which properties fail, and on what smallest input.\n"
        "3. Fix it by changing that one coefficient, and nothing else."
    ),
    "hint": (
        "Take x0 and the noise independent, each with unit variance. What is the variance "
        "of the output, as a function of `acp`? The denoiser's target, the x0 estimate and "
        "the reverse step all assume it is 1 at every step, for every `acp`. At acp = 0 and "
        "acp = 1 the bug gives 1 as well, so look in between: acp = 0.5."
    ),
    "reflection": {
        "variable": "WHY_LOSS_FALLS",
        "question": "Why does the training loss still fall with the bug in place?",
        # shown after the checks pass (python -m graders check / watch, pytest -k ex3)
        "model_answer": (
            "The loss only measures how well the denoiser recovers the noise from x_t and t. "
            "With the bug, x_t is still, at each step, one fixed mix of x0 and the noise that "
            "depends on t alone, so the network can learn to undo that mix and the loss "
            "falls. What the loss cannot see is whether the mix is the forward process the "
            "rest of DDPM assumes: the x0 estimate and the reverse step take x_t to have unit "
            "variance at every step, and the buggy x_t does not, so a well-fitted denoiser "
            "drives a sampler that reverses a different process from the one it was trained "
            "on. A falling loss says the network fits its targets, not that the targets are "
            "right."
        ),
    },
}

# Written by `python -m graders promote`; leave it as it is.
PROMOTION = None

# Your one sentence, before you fix anything (not graded; your instructor reads it):
WHY_LOSS_FALLS = ""


def forward_noise(x0: torch.Tensor, noise: torch.Tensor, acp) -> torch.Tensor:
    """x_t from clean data x0 and the noise, in one shot; acp is alpha-bar at step t."""
    return acp ** 0.5 * x0 + (1 - acp) * noise
