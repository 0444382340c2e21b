"""ex1 — predict, then run: one ring, two models (multimodality).

This file is written by the harness; you do not edit it. Read the prompt below, commit a
prediction, then let the measurement decide:

    python -m graders predict ex1 A      (or B, or C)
    python -m graders check ex1          (runs the toy and reports what happened)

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
    "id": "ex1",
    "title": "Predict, then run: one ring, two models",
    "kind": "predict",
    "points": 1,
    "effort": {"reading_minutes": 5, "runs": 1},   # minutes to read and think; check runs
    "prompt": (
        "The toy trains two networks of the same width on the same 2000 points of a noisy "
        "unit ring. One is a diffusion denoiser: trained to predict the noise added to a "
        "point, then sampled with a 50-step reverse loop. The other is a regression of the "
        "same width that maps a fresh draw of Gaussian noise straight to a ring point under "
        "squared error. Each model then produces 2000 samples. We measure how many of 8 "
        "equal angular sectors of the ring the samples near the ring occupy, and their mean "
        "distance from the centre. Which outcome do you expect?"
    ),
    "hint": (
        "Ask what each training objective rewards. For the regression: its input is fresh "
        "noise, so what single output keeps the squared error lowest over all the ring "
        "points it might be paired with?"
    ),
    "choices": {
        "A": "Both cover (nearly) all 8 sectors near radius 1, because the two networks have the "
             "same width and see the same points, so each can learn to put its samples on the "
             "ring.",
        "B": "Diffusion covers all 8 sectors near radius 1 and the regression none, because "
             "fresh noise says nothing about which ring point to give, so squared error pulls "
             "it to the centre.",
        "C": "The regression covers more sectors than diffusion, because it maps each noise "
             "draw straight to a point, while diffusion's sampling noise smears its samples "
             "off the ring.",
    },
    "answer_salt": "a48fe3cea220bf99",
    "answer_sha256": "2515a63f4a2cdb83f45a7cea815cc5db3589c491aafc14c3d0b0b37cd1e9e5c2",
    "explanation_sealed": (
        "CemVKggCF7xcN/+44cw7zDuxuAZL6a8gbiqyuBIpIYebhqhmVeg8GSjmLDnDb9/1/OMQsc2Nr9oi"
        "UHbjne/g5M0cZjJQt6t5+Gr2QFba+z46pItpqDBu3x4iMv7UnyGRhpjvBEL1kP3gNKSf0Drk7rCK"
        "8Srf/iuYXHW4SO0h/YyBMMLpId9BZUW+rWm1WZ2YZpwHQ9QILXn48Yrg+N2Wqiw3FK/zASYkSr6u"
        "LmwLfYvVbDJvLeEcbQGqCNDt6aP7V7KQeF9q0r73F3SxIhRB1sNAl/rH3y25DwGimQndAIhga9S2"
        "8GbLTZnZG4ry0l0U065uCqJUCLQsvYqcDVkeLuO5zb16bdE1HDS+D4PR3i4clW1Bi83QR0CWvles"
        "ceO5319GAsi+9FS4w105kA8ckyXOGYeTx7/j/bkui4z+CmqOgLVs3Pb8+epT2DT2mZ1EnHjD0hgS"
        "kaXpEzqWMI2Q9rOLZ5/1uIH52sXkGAINyrAgc5eX1potRe9ucAdYO2FDbK6u7klFTvPXS7l3NNfC"
        "qSPlPsnKBCaiCZ9F9bJrxjS5xG8h0w6Xc2FnWLKL0ovSU8H8yLaOeam3SCLczp3H7BHASc21rU9c"
        "dpW8bxeAov+Tu8tga7KLajm0wcIfLC8YzjQsXcJs7ZRrYAxUTkuJcSYkrJ99r+iu2cRRtycyaQQ8"
        "7mi8dRDhhLzQFmpRNfKeCP6jxROWuP7T02wUJeFGrkm95gTyBKcfjHH8GAneNKjPVHaBf43LcT5M"
        "KUqIMKK3V5E/x2XWMDcpA+7NtLJbrsv7X3eeklpa9q7lIlh6FmL7c/dEFv44/A/eJGKaoT61YBae"
        "K1OtnV7K4/ZaE+DaJN5dmb9SUsAL1CAp7Y3OZ/Q2/laYEzc7S1zPtjsw7NAKZOmRpb6nq4AyrS77"
        "KbVrhILy7hsaOKuPFkPtFeifU/xq6GOIlgUw1hoUuPo3UhmriQ95BzabQzhhC+m5tjgj5PyI+n2S"
        "PN7/"
    ),
}

# The one run that settles it: the exercise configuration, toy only (seconds, not minutes).
RUNS = {
    "toy": {
        "argv": ["--toy-only", "--seed", "0", "--denoising_steps", "50", "--model_dim", "64",
                 "--device", "cpu"],
        "config": {"toy_only": True, "seed": 0, "denoising_steps": 50, "model_dim": 64,
                   "break_mode": ""},
    },
}

# The numbers shown after the check: (label, run, metrics key).
NUMBERS = [
    ("diffusion: sectors covered (of 8)", "toy", "toy_diffusion_modes_covered"),
    ("diffusion: mean radius", "toy", "toy_diffusion_mean_radius"),
    ("diffusion: share within 0.2 of the ring", "toy", "toy_diffusion_ring_hit"),
    ("regression: sectors covered (of 8)", "toy", "toy_regress_modes_covered"),
    ("regression: mean radius", "toy", "toy_regress_mean_radius"),
    ("regression: share within 0.2 of the ring", "toy", "toy_regress_ring_hit"),
]


# One predicate per choice over the measured metrics ({run name: metrics.json}); each says
# when that choice is what happened. They are disjoint by construction (A needs the
# regression on >= 7 sectors and no more than diffusion, B needs it on <= 1, C needs it on
# more than diffusion), so at most one holds; in the gap between them none does, and the
# check then says the measurement matched no choice.
def choice_a(m: dict) -> bool:
    """both models cover >= 7 of 8 sectors, and the regression no more than diffusion"""
    toy = m["toy"]
    return (toy["toy_diffusion_modes_covered"] >= 7 and toy["toy_regress_modes_covered"] >= 7
            and toy["toy_regress_modes_covered"] <= toy["toy_diffusion_modes_covered"])


def choice_b(m: dict) -> bool:
    """diffusion covers >= 7 of 8 sectors with mean radius within 0.15 of 1 and at least half
    of its samples on the ring; the regression covers <= 1 sector at mean radius <= 0.3"""
    toy = m["toy"]
    return (toy["toy_diffusion_modes_covered"] >= 7
            and abs(toy["toy_diffusion_mean_radius"] - 1) <= 0.15
            and toy["toy_diffusion_ring_hit"] >= 0.5
            and toy["toy_regress_modes_covered"] <= 1
            and toy["toy_regress_mean_radius"] <= 0.3)


def choice_c(m: dict) -> bool:
    """the regression covers more sectors than diffusion"""
    toy = m["toy"]
    return toy["toy_regress_modes_covered"] > toy["toy_diffusion_modes_covered"]


PREDICATES = {"A": choice_a, "B": choice_b, "C": choice_c}


# The numbers the right choice's text states ("all 8", "none", "close to 1", "near the
# centre"), checked on the reference at seeds 0-4 by the authoring check.
def all_sectors_none_for_regression(m: dict) -> bool:
    """diffusion covers all 8 sectors; the regression covers none"""
    toy = m["toy"]
    return toy["toy_diffusion_modes_covered"] == 8 and toy["toy_regress_modes_covered"] == 0


def radii(m: dict) -> bool:
    """diffusion's mean radius is within 0.05 of 1; the regression's is under 0.1"""
    toy = m["toy"]
    return abs(toy["toy_diffusion_mean_radius"] - 1) < 0.05 and \
        toy["toy_regress_mean_radius"] < 0.1


CLAIMS = {"B": [all_sectors_none_for_regression, radii]}
