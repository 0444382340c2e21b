"""ex2 — predict, then run: how many denoising steps does it take?

This file is written by the harness; you do not edit it. Read the prompt below, commit a
prediction, then let the measurement decide:

    python -m graders predict ex2 A      (or B, or C)
    python -m graders check ex2          (runs the toy twice and reports what happened)

A wrong prediction does not lose points: the exercise is complete once you have committed a
prediction before a real run. Changing your mind later needs `--again`, and the first
prediction stays in the record.

Spoilers, honestly: the intended answer is stored only as a salted hash and its explanation
is sealed, so you will not read them here by accident. That is not secrecy; hashing each
letter, or evaluating the predicates below on numbers you imagine, would reveal it. Predict
first: the point is to find out whether your intuition holds.
"""

# Metadata, read by the graders without running this file (keep it a plain literal).
EXERCISE = {
    "id": "ex2",
    "title": "Predict, then run: fifty denoising steps or two",
    "kind": "predict",
    "points": 1,
    "effort": {"reading_minutes": 5, "runs": 1},   # minutes to read and think; check runs
    "prompt": (
        "The same ring toy runs twice. The first run uses 50 denoising steps; the second "
        "uses `--break few_steps`, which trains and samples the diffusion model with only "
        "2 steps (the noise schedule still runs from clean data to pure noise, in two "
        "strides instead of fifty). Everything else stays the same: data, width, training "
        "budget, seed. We compare ring_hit, the share of the 2000 diffusion samples that "
        "land within 0.2 of the unit circle. Which outcome do you expect?"
    ),
    "hint": (
        "Picture the first reverse step of each run: it starts from pure Gaussian noise. "
        "How much of the way to a clean point can one or two steps go, and what does the "
        "denoiser's best guess of a clean point look like when all it sees is noise?"
    ),
    "choices": {
        "A": "About the same ring_hit: the network and the data are identical, and the "
             "number of steps only changes how long sampling takes.",
        "B": "Clearly worse: ring_hit drops sharply and the samples are pulled inside the "
             "ring (mean radius under 0.9, against about 1 with 50 steps): one or two big "
             "reverse steps land on the denoiser's averaged guess of a clean point, and an "
             "average of ring points lies inside the ring.",
        "C": "Better: fewer steps inject less noise along the way, so more samples land on "
             "the ring.",
    },
    "answer_salt": "72309742818b94e5",
    "answer_sha256": "5c937735ae7a8d6ceb1e278025653e9dea3b67cb3bf910ba055b2e5bc3ed19b0",
    "explanation_sealed": (
        "nXBiDja0Le19FccHvSzsOkXKCCDJoyzBby19AQzU7EvULCevY/fBMUO7RUSB5/fiGJNd1XW0vEc5"
        "EUhj0yq20BC+bDTPWqkO+elxEJoHcq3WwInGQsTQ6jdGgBd1d9iQ3L2ZGwCesQtjci0CYOcu28X8"
        "8BGGh+3nWyIhVKz/Ee4/w0tN6GPNCD/HAv+CsbOuaM8y6P47X7fHwxwT7i58R+C27rRNcZE4NBIM"
        "VvRz9thIEUNr7MGqDvJyEVtwKsRd1qbfP0u882ikWGRAucccHFUUo41k+7JuUK9jrg2jXoduRkje"
        "TISJL3sT5lqTcqf4/VAGu1h5Bbs5zMUwxnxVGUiQGXqX6IazNHWep0rKoRuxPFhbvc/2KXRubPxd"
        "AWYGJFmuZ00zMUmCQYURF+u0r3201tlwz+u15QIf+ZAG6W0HdDc703sTm9PgyIIgxMFBpUaJFu6x"
        "SFk0aHjp1KIeBFiz8dj3Jx8eogVYW5U91sBwsO+Bi1ptNHmWACFXIOApo/JCLpavgtQDYgCykx9W"
        "pvv+7Qbo1j6jICJ9Jrhbeh0yFtCDqa+CXPkh5jA3bCvXflGlWhP2gPLKu+tyjTcI0D4+zZWQBR9N"
        "LkqGIJb4999wQ04uQ7CQyYYoyh/7XwCOpsqIDsWdL9r24PB8UYjDzJpSLUlyo7lfZ3nCXXH8shPb"
        "Rt+/3Vn0EjNedFHiY/9+fWIJsrgOj2xSdr+mfvJCBTC9S7CeBuXOWLN4W8x+5PJf1ksmOIaT9dqk"
        "dyF6QuavKNzNrEj3dpBXUyvOaeGxoM50CHlt8s0056l7VP/1XYH275PPjrCeGz3Y6W9GX8fV7TLK"
        "CCinuj76NW1SMrxwtHnXGKqkrcyZeWecDL1mPH6VpB8P1XokDuyScOLj7P41/g5jSBaJgQUzlkgw"
        "IgRz3DLOoZc5DVsiWRoYkDFA1EQf431y+QFCAfm9T/itijMwsVlprazoRxwiZSeGCr/tTcIXI+go"
        "0TTlHSb+X9khLL3kmOsBq6F9JaGzjAZAy+Pk5lIwhhZwggYeLvG+Ldj4b4qi2o4tXojrTLFFbnO8"
        "tmZTY7L8ft+1ZC+/A9SFuDrLZ2GRuTNmlMQOzA1ld2Il"
    ),
}

# The two runs that settle it: the exercise configuration, toy only, with and without the
# ablation (few_steps sets denoising_steps to 2, which metrics.json records).
_FLAGS = ["--toy-only", "--seed", "0", "--denoising_steps", "50", "--model_dim", "64",
          "--device", "cpu"]
RUNS = {
    "full": {
        "argv": _FLAGS,
        "config": {"toy_only": True, "seed": 0, "denoising_steps": 50, "model_dim": 64,
                   "break_mode": ""},
    },
    "few_steps": {
        "argv": [*_FLAGS, "--break", "few_steps"],
        "config": {"toy_only": True, "seed": 0, "denoising_steps": 2, "model_dim": 64,
                   "break_mode": "few_steps"},
    },
}

# The numbers shown after the check: (label, run, metrics key).
NUMBERS = [
    ("50 steps: share within 0.2 of the ring", "full", "toy_diffusion_ring_hit"),
    ("2 steps:  share within 0.2 of the ring", "few_steps", "toy_diffusion_ring_hit"),
    ("50 steps: sectors covered (of 8)", "full", "toy_diffusion_modes_covered"),
    ("2 steps:  sectors covered (of 8)", "few_steps", "toy_diffusion_modes_covered"),
    ("50 steps: mean radius", "full", "toy_diffusion_mean_radius"),
    ("2 steps:  mean radius", "few_steps", "toy_diffusion_mean_radius"),
    ("50 steps: final training loss", "full", "toy_final_loss"),
    ("2 steps:  final training loss", "few_steps", "toy_final_loss"),
]


def ring_hit_change(m: dict) -> float:
    """ring_hit with 2 steps minus ring_hit with 50 (negative: fewer samples on the ring)."""
    return m["few_steps"]["toy_diffusion_ring_hit"] - m["full"]["toy_diffusion_ring_hit"]


# One predicate per choice over the measured metrics ({run name: metrics.json}). They cut the
# change in ring_hit into disjoint intervals: C at or above +0.05, A strictly inside +-0.05,
# B at or below -0.20. A change between -0.20 and -0.05 matches no choice, and the check says
# so rather than forcing a letter.
def choice_a(m: dict) -> bool:
    """ring_hit changes by less than 0.05 either way"""
    return abs(ring_hit_change(m)) < 0.05


def choice_b(m: dict) -> bool:
    """ring_hit drops by at least 0.20"""
    return ring_hit_change(m) <= -0.20


def choice_c(m: dict) -> bool:
    """ring_hit rises by at least 0.05"""
    return ring_hit_change(m) >= 0.05


PREDICATES = {"A": choice_a, "B": choice_b, "C": choice_c}


# The numbers the right choice's text states, checked on the reference at seeds 0-4 by the
# authoring check (graders.predict.authoring.false_claims): the letter and its reason.
def pulled_inside(m: dict) -> bool:
    """with 2 steps the mean radius is under 0.9"""
    return m["few_steps"]["toy_diffusion_mean_radius"] < 0.9


def full_on_ring(m: dict) -> bool:
    """with 50 steps the mean radius is within 0.05 of 1"""
    return abs(m["full"]["toy_diffusion_mean_radius"] - 1) < 0.05


CLAIMS = {"B": [choice_b, pulled_inside, full_on_ring]}
