"""The chapter's claims, measured on real runs of reference/diffusion.py at seed 0 (CPU).

These are the slowest tests in the suite (three full runs, side by side): they are what makes
the prose's statements true rather than hoped for.
"""

import json
import subprocess
import sys

import pytest

from tests import ROOT


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    flags = {"default": [], "few_steps": ["--break", "few_steps"],
             "wrong_schedule": ["--break", "wrong_schedule"]}
    # The three runs at once: each uses one thread, so on two cores the wall time is well under
    # three runs' worth.
    procs = {name: subprocess.Popen([sys.executable, "reference/diffusion.py", "--seed", "0",
                                     "--out", str(out / name), *extra], cwd=ROOT, text=True,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for name, extra in flags.items()}
    metrics = {}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=1200)
        assert proc.returncode == 0, err[-2000:]
        metrics[name] = json.loads((out / name / "metrics.json").read_text())
    return metrics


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
    assert broken["success_rate"] < base["success_rate"]


def test_wrong_schedule_never_reaches_noise_and_degrades(runs):
    base, broken = runs["default"], runs["wrong_schedule"]
    assert broken["schedule_final_acp"] > 0.99 and base["schedule_final_acp"] < 1e-3
    assert broken["toy_final_loss"] >= base["toy_final_loss"] + 0.2
    assert broken["toy_diffusion_ring_hit"] <= base["toy_diffusion_ring_hit"] - 0.1
    assert broken["success_rate"] < base["success_rate"]
