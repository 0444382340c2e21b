"""The DDPM core of reference/diffusion.py: schedule, forward process, reverse step, ring metric."""

import math
import re
from pathlib import Path

import pytest
import torch

from reference import diffusion as d

REFERENCE = Path(d.__file__)


def test_import_has_no_side_effects(tmp_path):
    import subprocess
    import sys
    code = "import reference.diffusion as d, torch; print(torch.get_num_threads() > 0)"
    res = subprocess.run([sys.executable, "-c", code], cwd=REFERENCE.parents[1], text=True,
                         capture_output=True, env={"PYTHONPATH": str(REFERENCE.parents[1]),
                                                   "PATH": "/usr/bin:/bin"}, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "True" and res.stderr == ""
    for name in ("make_schedule", "q_sample", "p_sample_loop", "Denoiser", "ring_stats"):
        assert callable(getattr(d, name))


@pytest.mark.parametrize("steps", [2, 10, 50, 100, 1000])
def test_cosine_schedule_properties(steps):
    s = d.make_schedule(steps)
    assert s.beta.dtype == torch.float32 and len(s.beta) == steps
    assert torch.all(s.beta > 0) and torch.all(s.beta <= 0.999)
    assert torch.all(s.acp[1:] < s.acp[:-1]), "alpha-bar must decrease"
    assert s.acp[-1] < 1e-3, "alpha-bar must end near 0 (pure noise)"
    assert s.acp[-1] > 1e-12, "the off-by-one (acp_full[1:]) would give ~1e-33"
    assert s.acp_prev[0] == 1.0
    torch.testing.assert_close(s.acp_prev[1:], s.acp[:-1], rtol=0, atol=0)
    torch.testing.assert_close(s.acp, torch.cumprod(1 - s.beta, 0), rtol=0, atol=0)
    assert s.sigma[0] == 0.0 and torch.all(s.sigma[1:] > 0)


def test_wrong_schedule_never_reaches_noise():
    s = d.make_schedule(100, "wrong_schedule")
    assert 0.99 < s.acp[-1].item() < 0.999
    torch.testing.assert_close(s.beta[0], torch.tensor(1e-6))
    torch.testing.assert_close(s.beta[-1], torch.tensor(1e-4))


def test_unknown_schedule_is_an_error():
    with pytest.raises(ValueError, match="unknown schedule"):
        d.make_schedule(10, "linear")


def test_q_sample_keeps_unit_variance_and_endpoints():
    gen = torch.Generator().manual_seed(0)
    x0, noise = torch.randn(200_000, generator=gen), torch.randn(200_000, generator=gen)
    for acp in (0.01, 0.3, 0.5, 0.9):
        assert abs(d.q_sample(x0, noise, acp).var().item() - 1) < 0.02
    torch.testing.assert_close(d.q_sample(x0, noise, 1.0), x0)
    torch.testing.assert_close(d.q_sample(x0, noise, 0.0), noise)


def test_posterior_mean_last_step_is_x0_and_matches_formula():
    s = d.make_schedule(100)
    gen = torch.Generator().manual_seed(1)
    x_t, x0 = torch.randn(64, 2, generator=gen), torch.randn(64, 2, generator=gen)
    last = d.posterior_mean(x_t, x0, s.beta[0], s.acp[0], s.acp_prev[0])
    # acp_prev = 1 at t = 0: the x_t weight is exactly 0, the x0 weight beta / (1 - acp) is 1
    # up to float32 rounding of 1 - (1 - beta) (beta_0 ~ 4e-5, so ~1e-5 relative).
    assert torch.all(d.posterior_mean(x_t, torch.zeros_like(x0), s.beta[0], s.acp[0], 1.0) == 0)
    torch.testing.assert_close(last, x0, rtol=5e-5, atol=0)
    t = 40
    b, a, ap = s.beta[t].double(), s.acp[t].double(), s.acp_prev[t].double()
    expect = (b * ap.sqrt() / (1 - a) * x0.double()
              + (1 - ap) * (1 - b).sqrt() / (1 - a) * x_t.double())
    got = d.posterior_mean(x_t, x0, s.beta[t], s.acp[t], s.acp_prev[t])
    torch.testing.assert_close(got.double(), expect, rtol=1e-5, atol=1e-6)


def test_time_embedding_shape_and_values():
    emb = d.time_embedding(torch.tensor([0, 5]))
    assert emb.shape == (2, d.TIME_DIM)
    torch.testing.assert_close(emb[0], torch.cat([torch.zeros(16), torch.ones(16)]))
    torch.testing.assert_close(emb[1, 0], torch.tensor(math.sin(5.0)))


def test_against_diffusers_ddpm_scheduler():
    """An independent oracle: diffusers' DDPMScheduler with the same schedule and noise."""
    import diffusers  # the test-only oracle, pinned in the lock
    steps = 100
    ours = d.make_schedule(steps)
    theirs = diffusers.DDPMScheduler(
        num_train_timesteps=steps, beta_schedule="squaredcos_cap_v2", variance_type="fixed_small",
        clip_sample=True, clip_sample_range=d.X0_CLIP, prediction_type="epsilon")
    theirs.set_timesteps(steps)
    assert torch.equal(ours.beta, theirs.betas), "betas must agree bit for bit"
    torch.testing.assert_close(ours.acp, theirs.alphas_cumprod, rtol=1e-6, atol=0)

    def eps_model(x, t, obs=None):  # any smooth function of (x, t) will do for the comparison
        t = torch.as_tensor(t, dtype=torch.float32).reshape(-1, 1) / steps  # int or one per row
        return torch.tanh(x) * (0.5 + t) + 0.1 * torch.cos(3 * t)

    x_start = torch.randn(256, 2, generator=torch.Generator().manual_seed(3))
    gen = torch.Generator().manual_seed(4)
    draws = [torch.randn(256, 2, generator=gen) for _ in range(steps - 1)]  # one per t > 0
    noise = torch.stack([x_start, *draws, torch.zeros(256, 2)])
    x_ours = d.p_sample_loop(eps_model, ours, noise)

    gen = torch.Generator().manual_seed(4)
    x = x_start.clone()
    for t in theirs.timesteps:
        eps = eps_model(x, torch.full((256,), int(t)))
        x = theirs.step(eps, t, x, generator=gen).prev_sample
    torch.testing.assert_close(x_ours, x, atol=1e-5, rtol=1e-4)


def test_ring_stats_tells_ring_from_blob():
    gen = torch.Generator().manual_seed(0)
    ring = d.make_ring(2000, gen)
    blob = 0.7 * torch.randn(2000, 2, generator=gen)
    centre = 0.05 * torch.randn(2000, 2, generator=gen)
    r, b, c = d.ring_stats(ring), d.ring_stats(blob), d.ring_stats(centre)
    assert r["ring_hit"] > 0.99 and r["modes_covered"] == 8
    assert b["ring_hit"] < 0.4, "a Gaussian blob must not score as a ring"
    assert 0.8 < b["mean_radius"] < 0.95 and b["modes_covered"] == 8  # why radius alone fails
    assert c["ring_hit"] == 0 and c["modes_covered"] == 0 and c["mean_radius"] < 0.1


def test_ring_stats_counts_sectors():
    angles = torch.tensor([0.1, 0.2, 1.0]).repeat_interleave(100)  # two sectors
    pts = torch.stack([angles.cos(), angles.sin()], 1)
    assert d.ring_stats(pts)["modes_covered"] == 2


def test_sampling_is_a_deterministic_function_of_its_noise():
    torch.manual_seed(0)
    model = d.Denoiser(2, 32, 10)
    sched = d.make_schedule(10)
    noise = torch.randn(11, 50, 2, generator=torch.Generator().manual_seed(9))
    assert torch.equal(d.p_sample_loop(model, sched, noise), d.p_sample_loop(model, sched, noise))


def test_denoiser_normaliser_guards_constant_dimensions():
    low, high = torch.tensor([-1.0, 2.0, 0.0]), torch.tensor([1.0, 2.0, 4.0])
    model = d.Denoiser(2, 16, 5, cond_dim=3, obs_low=low, obs_high=high)
    scaled = lambda obs: obs * model.obs_scale + model.obs_shift  # noqa: E731
    torch.testing.assert_close(scaled(low), torch.tensor([-1.0, -1.0, -1.0]))
    torch.testing.assert_close(scaled(high), torch.tensor([1.0, -1.0, 1.0]))  # constant: no 0/0
    out = model(torch.zeros(4, 2), torch.zeros(4, dtype=torch.long), high.expand(4, 3))
    assert out.shape == (4, 2) and torch.isfinite(out).all()
    assert {"obs_scale", "obs_shift"} <= set(model.state_dict()), "a checkpoint carries them"


def test_denoiser_takes_one_step_per_row_or_one_for_all():
    torch.manual_seed(0)
    model = d.Denoiser(2, 16, 5, cond_dim=3, obs_low=-torch.ones(3), obs_high=torch.ones(3))
    x, obs = torch.randn(4, 2), torch.randn(4, 3)
    torch.testing.assert_close(model(x, 3, obs), model(x, torch.full((4,), 3), obs),
                               rtol=0, atol=0)


def test_regions_are_the_seven_in_order():
    lines = REFERENCE.read_text().splitlines()
    marks = [(m.group(1), m.group(2)) for line in lines
             if (m := re.fullmatch(r"# --- (region|endregion): ([a-z0-9_]+) ---", line))]
    names = ["setup", "core", "toy", "data", "train", "eval", "report"]
    assert marks == [(k, n) for n in names for k in ("region", "endregion")]
    # 455: the training step in the open (zero_grad, backward, step) and LeRobot's two-part
    # state cost a few lines; teaching material stays short
    assert len(lines) <= 455, "the reference is teaching material: keep it short"


def test_parse_args_defaults_and_bad_values(capsys):
    a = d.parse_args([])
    assert (a.denoising_steps, a.model_dim, a.epochs, a.batch_size, a.num_demos) == (
        100, 128, 300, 128, 100)
    assert d.parse_args(["--break", "few_steps"]).denoising_steps == 2
    assert d.parse_args(["--toy-only"]).toy_only
    for bad in (["--denoising_steps", "0"], ["--eval_episodes", "-3"], ["--break", "nope"],
                ["--lr", "-1"]):
        with pytest.raises(SystemExit) as exc:
            d.parse_args(bad)
        assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--denoising_steps must be positive, got 0" in err and "--lr must be positive" in err


def test_wilson_interval():
    lo, hi = d.wilson_interval(0, 50)
    assert lo == 0 and 0.06 < hi < 0.08
    lo, hi = d.wilson_interval(25, 50)
    assert lo < 0.5 < hi and abs((lo + hi) / 2 - 0.5) < 1e-9


def test_adam_matches_torch_optim_adam():
    torch.manual_seed(0)
    ours, theirs = torch.nn.Linear(5, 3), torch.nn.Linear(5, 3)
    theirs.load_state_dict(ours.state_dict())
    opt_ours = d.Adam(ours.parameters(), lr=1e-2)
    opt_theirs = torch.optim.Adam(theirs.parameters(), lr=1e-2)
    x, y = torch.randn(64, 5), torch.randn(64, 3)
    for _ in range(200):  # the same three calls drive both
        opt_ours.zero_grad()
        ((ours(x) - y) ** 2).mean().backward()
        opt_ours.step()
        opt_theirs.zero_grad()
        ((theirs(x) - y) ** 2).mean().backward()
        opt_theirs.step()
    for p, q in zip(ours.parameters(), theirs.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
