"""The chapter's claims, measured on real runs of reference/diffusion.py at seed 0 (CPU).

One full run at the defaults (the slowest test in the suite), beside the two ablations' ring
toys. The chapter states its numbers from chapter/figures/ (five seeds, `python -m
reference.figures`), and `site_render check` holds every claim against them; the test below
that compares the figures' seed 0 with these runs is what makes those numbers this program's
output rather than hoped for.
"""

import json
import math
import subprocess
import sys

import pytest

from reference.diffusion import parse_args
from tests import ROOT

pytestmark = pytest.mark.training  # what make quick leaves out (tests/conftest.py)

RUNS = {"default": [], "few_steps": ["--break", "few_steps", "--toy-only"],
        "wrong_schedule": ["--break", "wrong_schedule", "--toy-only"]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    # At once: each uses one thread, and the two toys end long before the full run.
    procs = {name: subprocess.Popen([sys.executable, "reference/diffusion.py", "--seed", "0",
                                     "--out", str(out / name), *extra], cwd=ROOT, text=True,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for name, extra in RUNS.items()}
    metrics = {}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=1200)
        assert proc.returncode == 0, err[-2000:]
        metrics[name] = json.loads((out / name / "metrics.json").read_text())
    return metrics


def figure(name: str) -> dict:
    return json.loads((ROOT / f"chapter/figures/{name}.json").read_text())


def test_toy_ring_is_crisp_and_regression_collapses(runs):
    m = runs["default"]
    assert m["toy_diffusion_modes_covered"] == 8
    assert m["toy_diffusion_ring_hit"] >= 0.8
    assert m["toy_regress_modes_covered"] <= 1
    assert m["toy_regress_mean_radius"] < 0.2


def test_trained_policy_beats_untrained_with_separated_intervals(runs):
    m = runs["default"]
    assert m["config"]["eval_episodes"] >= 50
    assert m["success_rate"] > m["baseline_success_rate"]
    lo, hi = m["success_ci95"]
    assert lo <= m["success_rate"] <= hi
    assert lo > m["baseline_success_ci95"][1], "the 95 % intervals must not overlap"


def test_few_steps_trains_to_lower_loss_but_samples_worse(runs):
    base, broken = runs["default"], runs["few_steps"]
    assert broken["config"]["denoising_steps"] == 2
    assert broken["toy_final_loss"] < base["toy_final_loss"]
    assert broken["toy_diffusion_ring_hit"] <= base["toy_diffusion_ring_hit"] - 0.2
    # The policy with two steps (worse at every seed: the chapter's claim two_step_policy_worse,
    # held against the figures) is what `--break few_steps` trains: the same arguments.
    few, two = parse_args(["--break", "few_steps"]), parse_args(["--denoising_steps", "2"])
    few.break_mode = ""
    assert few == two


def test_wrong_schedule_never_reaches_noise_and_degrades(runs):
    base, broken = runs["default"], runs["wrong_schedule"]
    assert broken["schedule_final_acp"] > 0.99 and base["schedule_final_acp"] < 1e-3
    assert broken["toy_final_loss"] >= base["toy_final_loss"] + 0.2
    assert broken["toy_diffusion_ring_hit"] <= base["toy_diffusion_ring_hit"] - 0.1


def _same(measured: float, stored: float) -> bool:
    """The figures keep four decimals, metrics.json six significant digits: the same number
    rounded twice differs by less than 1e-4."""
    return math.isclose(measured, stored, abs_tol=1e-4)


# How many of the 50 held-out PushT episodes of the trained policy may end the other way than in
# chapter/figures/ when this machine's CPU is not the one that made them. Each run is
# bit-reproducible on one machine, but MKL, oneDNN and ATen pick their kernels by CPU, so the
# trained weights differ in the last bits, and a rollout of 300 contact-rich steps carries that
# into whether a borderline episode succeeds. Seen on an AMD EPYC with AVX-512, every library
# version as the figures record: `python -m reference.figures` flipped 0 to 10 episodes of each
# of its 15 trained policies (seed 0 at 100 steps: one, episode 21), while every final loss, every
# ring-toy number and every untrained episode stayed the same. So what shows that the command
# line trains what figures.py trains is the loss (to 1e-4), the toys and the untrained episodes,
# all exact; the trained episodes must be the figures', or, on another CPU, differ in at most
# CPU_FLIPS.
CPU_FLIPS = 12


def test_the_chapters_figures_at_seed_0_are_these_runs(runs):
    """chapter/figures/ was written by reference/figures.py, which calls the program's
    functions rather than its command line: its seed 0 must be what the command line gives.
    On the machine that made the figures that is exact; on another CPU the losses and toys are
    still the same, and the trained policy's episodes the same but for at most CPU_FLIPS
    borderline ones (its aggregates are then checked against this run's own episodes)."""
    ring, pusht = figure("ring")["seeds"]["0"], figure("pusht")["seeds"]["0"]
    toys = {"default": ring["diffusion"]["steps_100"],
            "few_steps": ring["diffusion"]["steps_2"], "wrong_schedule": ring["wrong_schedule"]}
    for name, stored in toys.items():
        m = runs[name]
        assert m["toy_diffusion_modes_covered"] == stored["modes_covered"], name
        for key, measured in (("ring_hit", "toy_diffusion_ring_hit"),
                              ("mean_radius", "toy_diffusion_mean_radius"),
                              ("final_loss", "toy_final_loss")):
            assert _same(m[measured], stored[key]), (name, key, m[measured], stored[key])
    assert _same(runs["wrong_schedule"]["schedule_final_acp"], ring["wrong_schedule"]["final_acp"])
    m = runs["default"]
    assert _same(m["toy_regress_mean_radius"], ring["regression"]["mean_radius"])
    assert _same(m["final_train_loss"], pusht["steps_100"]["final_train_loss"])
    for stored, prefix, flips in ((pusht["steps_100"], "", CPU_FLIPS),
                                  (pusht["untrained"], "baseline_", 0)):
        episodes, kept = m[f"{prefix}episode_success"], stored["episode_success"]
        assert len(episodes) == len(kept) == stored["episodes"]
        flipped = [i for i, (a, b) in enumerate(zip(episodes, kept, strict=True)) if a != b]
        assert len(flipped) <= flips, (prefix, "episodes that differ:", flipped)
        assert math.isclose(m[f"{prefix}success_rate"], sum(episodes) / len(episodes))
        if not flipped:
            assert _same(m[f"{prefix}success_rate"], stored["success_rate"])
            assert math.isclose(m[f"{prefix}mean_return"], stored["mean_return"], abs_tol=1e-3)
            assert all(_same(a, b) for a, b in zip(m[f"{prefix}success_ci95"],
                                                   stored["success_ci95"], strict=True))
