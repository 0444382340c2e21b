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
        "B": "Clearly worse: ring_hit drops sharply, because two reverse steps cannot remove "
             "the noise, so the samples stay under-denoised and scattered off the ring.",
        "C": "Better: fewer steps inject less noise along the way, so more samples land on "
             "the ring.",
    },
    "answer_salt": "72309742818b94e5",
    "answer_sha256": "5c937735ae7a8d6ceb1e278025653e9dea3b67cb3bf910ba055b2e5bc3ed19b0",
    "explanation_sealed": (
        "nXBiDja0Le19FccHvSzsOkbLGWiFtijabyxsEhnVv1qcOnO4dqHWJkSrF0adqPOqFdJKkG+09VMz"
        "QwlinCXz0xHsbmHERrNd868lC9IDcq3WwInGQsTQ6jdGgFZ6I5eKmaDVSlKNvE4pdy8BNOMy1orh"
        "vhnDle6mXj0hUrvsAP8wzgJW7iyZbirdCqyB7e3rKc85oex+Habc0hwQ/iVgXbOm8vdbI9MuNhNN"
        "Q+Rypc4aDEo5uMC8DvBwVFtob8ZT2K2LcFSqoSutQXJX4JMBVU8b5t1q5LloEbxu7xblHZxzTwya"
        "RZGeZnsX/FDXZKHz7QIK4wsqA/Uk2N9nxlhdAFDcGmDR+ZH3Z3SL91uPoQS1LRYSp9fmfTdicahO"
        "CCsIOUmucEkzcFXRD41TW/P6qn2z1tMiyaKo9i8S5IdOr2MNODB9lgwIhtWnjo0vxMtBv0bARu7+"
        "DUw/ZXj71qIcRU2zvNvoJx8erEsURoksmtc5sOfG2GgkIX/SVCJQZbMzo/pFLo2pgtQJYwK1glxN"
        "s/v+7Qboyi21ImthJ64LPQEkRdDZ4I2BCP1j/S0mbDfEc0elXRK/h/+Vu/4gmzcC3HA4n5rfGQpX"
        "ekuXII3iudQ/UkIoEOeQycIo3wbwXweSppqaVICNK97ytex/UZnfiZ9JLR13pLsMM3jJDnb3vkDK"
        "Dtvrnl/oHSYbLgbZK/BlNHgfsqMDgClKbfrvfrNOG3y9WeOWEfLOTrN6VN1zq+gQ1UV0MJDS89zv"
        "dwM/QP2qKI6MrkOkd9ldXRCGbvrl5sJ9BWRjsOYv56kpAOTxEIXo65DUx7HQAyydpH5VTdvJ7TLK"
        "CDCgrG2zdGlWfrBwtGHXA6v29NSFLXvUGb4n"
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
