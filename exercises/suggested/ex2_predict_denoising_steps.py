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
        "A": "Clearly worse: ring_hit falls by 0.20 or more and the mean radius drops under 0.9, "
             "because two big reverse steps stop near the denoiser's averaged guess of a clean "
             "point.",
        "B": "About the same: ring_hit moves by less than 0.05, because the network, the data "
             "and the training budget are identical, and the step count only sets how long "
             "sampling takes.",
        "C": "Better: ring_hit rises by 0.05 or more, because two steps inject far less fresh "
             "noise along the way than fifty, so fewer samples are knocked off the ring.",
    },
    "answer_salt": "72309742818b94e5",
    "answer_sha256": "44df748b73946e772a4223ac36770b73b5c680c9993442056a4f46d1b396c961",
    "explanation_sealed": (
        "YhxDVWSDej0OnZETklbftI3CsvhgXYeEQvaUWMSYHHetczHDrOZdY6BQnrahFQYUtLQskWOrEOxl"
        "J1Dd357aDe8NHShX8X2MDnwGiBJ8LDbENpJjEHvRMGZksKAdevvPk/jgIp83w/XPrdCUbKtP4VLb"
        "rAUfV2XTJ2V9VqhPMKRu5FuzH1+8FZo5pIKM3tHgyDTl4yfQt2GMPQWprOPJl4TH38gx2W86+217"
        "5QNRIf8qIEb635iVZAZneMOdmkliyuxUZunWbvp5Jd139t16UBhN94RjQdULnYq9TCPTOknlab3I"
        "wHWQCnMApMPyx0KZI2g86wt59VGc/jEIagYsUHUnKiVmlD7+ZH4wbUTAFWLTymzIC2PYjbKCotjm"
        "AWsPBBu4YzYKmSDpvu/sbBDPzd9eQCMcDeTla0HOOq7cJMuNf0nHKai7b49Kc8Vav2EL6ZjaEpc8"
        "SZmMLQwoXoyQzn8TKH5Ps0rKRnjQrsH7ATh/dzjRglNqCXHz8zVSx+8spa15WXCgSrYP/JIV/qaq"
        "ASYWQ57EaXyck44r+kbYisdumnazXsP8IJnXHI4ya/EZPG6ZwYqy+y9+pw5B8ZYwpN1SlGb6FBBf"
        "GRoUn8KUhlj5JQBol75tnkwHsT9iC1ZKFGZ11rHiO1I4434aJ0QvIupWxBcnMNbH66JcIqs4pFZt"
        "GNnTIT+9nt2k7PCmzZq+Q04Edx7DuUqaEvOV+Z0tN1jCJJ8jPNaSqZiHg7mgaS1aFTcdjJjA/I8W"
        "pZRL4UDELAvZmx8VMAFCS3Un56u6o2Fwe6kTjlInfhHvstjwqcKnDBB+5vMApNwBTgUWymrNukFg"
        "RyLymOQ2eps3wLSsY6JceviapJVwNlhvXZ6ZGjopKeYHyakrJcjTlB+vaHYQPEcgYMV14xJSlEtj"
        "t+O8ZHr8eOwA6EN1G8mWHA/T2XLiSVts4BZv+QletZLm8yoPoEk8yeF97EOyS75UgQV3rqTWzfPm"
        "Qi1UCBUGyksBvbfEqnlczBbvPM3fgkDOSXVSWaQ6ZQ91CD6r1WI9/jw7EM36b62HpZe+cwAvcJ1F"
        "6ldNC0NH2wGGvkcazpdthdVKIAsKA2IG0dDxEWMwKtVN"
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
# change in ring_hit into disjoint intervals: A at or below -0.20, B strictly inside +-0.05,
# C at or above +0.05. A change between -0.20 and -0.05 matches no choice, and the check says
# so rather than forcing a letter.
def choice_a(m: dict) -> bool:
    """ring_hit drops by at least 0.20"""
    return ring_hit_change(m) <= -0.20


def choice_b(m: dict) -> bool:
    """ring_hit changes by less than 0.05 either way"""
    return abs(ring_hit_change(m)) < 0.05


def choice_c(m: dict) -> bool:
    """ring_hit rises by at least 0.05"""
    return ring_hit_change(m) >= 0.05


PREDICATES = {"A": choice_a, "B": choice_b, "C": choice_c}


# The numbers the right choice's text states, checked on the reference at seeds 0-4 by the
# authoring check (graders.authoring.predict_claims.false_claims): the letter and its reason.
def pulled_inside(m: dict) -> bool:
    """with 2 steps the mean radius is under 0.9"""
    return m["few_steps"]["toy_diffusion_mean_radius"] < 0.9


def full_on_ring(m: dict) -> bool:
    """with 50 steps the mean radius is within 0.05 of 1"""
    return abs(m["full"]["toy_diffusion_mean_radius"] - 1) < 0.05


CLAIMS = {"A": [choice_a, pulled_inside, full_on_ring]}
