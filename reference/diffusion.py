"""DDPM from scratch: a ring toy, then a diffusion policy for PushT (chapter 1.4).

    python reference/diffusion.py --seed 0 --device cpu   [--toy-only] [--break few_steps]

Seven regions: `core` is the method, `toy` why it matters, `data`/`train`/`eval` the policy."""

# --- region: setup ---
from __future__ import annotations

import dataclasses
import gc
import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

if __package__ in (None, ""):  # run as a script: make `reference.pusht` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reference import plumbing  # noqa: E402  (command line, Adam, output files)
from reference.plumbing import Adam, arg, cli_parser, flag_of, progress, progress_bar  # noqa: E402


@dataclasses.dataclass
class Args:
    seed: int = arg(0, "seed for every random draw (data, init, batches, sampler noise)")
    denoising_steps: int = arg(100, "T: diffusion steps, used for training and for sampling")
    model_dim: int = arg(128, "hidden width of the denoiser (and of the regression baseline)")
    # 3e-3, not the published 1e-3: measured at seed 0, 1e-3 leaves the policy under-trained
    # after 300 epochs (26 % success against 64 % at 3e-3 on 50 episodes, same time).
    lr: float = arg(3e-3, "Adam learning rate for the policy (constant: a decay under-trains)")
    epochs: int = arg(300, "passes over the demonstration frames")
    batch_size: int = arg(128, "policy training batch size")
    num_demos: int = arg(100, "expert demonstrations to generate")
    # 50, not the published 20: batched evaluation makes episodes cheap, and at 20 the 95 %
    # intervals of trained and untrained success rates are too wide to tell them apart.
    eval_episodes: int = arg(50, "held-out evaluation episodes per policy")
    out: str = arg("outputs/ch1.4-diffusion", "output folder (metrics.json, pictures, demos/)")
    data: str = arg("", "use this existing LeRobot dataset instead of generating demos")
    # The models are tiny: a GPU would spend more time on transfers than it saves.
    device: str = arg("cpu", "torch device (this teaching version runs on the CPU)",
                      choices=("cpu",))
    break_mode: str = arg("", "an ablation to run", flag="--break",
                          choices=("few_steps", "wrong_schedule"))
    rerun: bool = arg(False, "also write a .rrd recording (needs the optional rerun-sdk)")
    toy_only: bool = arg(False, "run only the ring toy (setup, core, toy, report)",
                         flag="--toy-only")


def parse_args(argv: list[str] | None = None) -> Args:
    parser = cli_parser(Args, description=__doc__.splitlines()[0])
    args = Args(**vars(parser.parse_args(argv)))
    for f in dataclasses.fields(Args):  # every number but the seed counts something: > 0
        value = getattr(args, f.name)
        if f.type in ("int", "float") and f.name != "seed" and value <= 0:
            parser.error(f"{flag_of(f)} must be positive, got {value}")
    if args.break_mode == "few_steps":  # the ablation: two steps, for training and sampling
        args.denoising_steps = 2
    return args
# --- endregion: setup ---


# --- region: core ---
TIME_DIM = 32  # width of the timestep embedding
X0_CLIP = 3.0  # the data are standardised, so a clean sample lies well inside +-3


def time_embedding(t: torch.Tensor, dim: int = TIME_DIM) -> torch.Tensor:
    """Sinusoidal embedding of integer timesteps: half sines, half cosines."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    angles = t.float()[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=1)


@dataclasses.dataclass
class Schedule:
    """Everything the forward and reverse processes need, one entry per timestep t = 0..T-1."""
    beta: torch.Tensor      # noise added by step t
    alpha: torch.Tensor     # 1 - beta
    acp: torch.Tensor       # alpha-bar: cumulative product of alpha up to and including t
    acp_prev: torch.Tensor  # alpha-bar one step earlier (1 before the first step)
    sigma: torch.Tensor     # standard deviation of the noise the reverse step injects

    @property
    def steps(self) -> int:
        return len(self.beta)


def make_schedule(steps: int, kind: str = "cosine") -> Schedule:
    """The cosine schedule of Nichol & Dhariwal (or the broken linear one of `--break`)."""
    if kind == "cosine":
        u = torch.arange(steps + 1, dtype=torch.float64)
        f = torch.cos((u / steps + 0.008) / 1.008 * math.pi / 2) ** 2
        acp_full = f / f[0]
        beta = (1 - acp_full[1:] / acp_full[:-1]).clamp(1e-8, 0.999).float()
    elif kind == "wrong_schedule":  # tiny betas: alpha-bar never gets near 0
        beta = torch.linspace(1e-6, 1e-4, steps, dtype=torch.float32)
    else:
        raise ValueError(f"unknown schedule {kind!r}")
    alpha = 1 - beta
    # acp[t] is acp_full[t + 1] up to the clamp: acp_full[0] = 1 is the clean data. Taking
    # acp_full[:-1] instead would be the classic off-by-one (every step one step too clean).
    acp = torch.cumprod(alpha, dim=0)
    acp_prev = torch.cat([torch.ones(1), acp[:-1]])
    # Posterior variance beta-tilde; it is exactly 0 at t = 0, clamp before the square root.
    var = beta * (1 - acp_prev) / (1 - acp)
    sigma = var.clamp(min=1e-20).sqrt()
    sigma[0] = 0.0  # the last reverse step adds no noise
    return Schedule(beta, alpha, acp, acp_prev, sigma)


def q_sample(x0: torch.Tensor, noise: torch.Tensor, acp) -> torch.Tensor:
    """Forward process in one shot: x_t = sqrt(acp) x0 + sqrt(1 - acp) noise.

    Signal power acp plus noise power (1 - acp) is 1, so unit-variance data stay unit variance.
    """
    return acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise


def posterior_mean(x_t, x0, beta_t, acp_t, acp_prev):
    """Mean of q(x_{t-1} | x_t, x0): a weighted blend of the clean guess and the noisy input."""
    alpha_t = 1 - beta_t
    return (beta_t * acp_prev ** 0.5 / (1 - acp_t)) * x0 + \
        ((1 - acp_prev) * alpha_t ** 0.5 / (1 - acp_t)) * x_t


class Denoiser(nn.Module):
    """eps_theta(x_t, t [, obs]): an MLP that predicts the noise inside x_t."""

    def __init__(self, x_dim: int, hidden: int, steps: int, cond_dim: int = 0,
                 obs_low: torch.Tensor | None = None, obs_high: torch.Tensor | None = None):
        super().__init__()
        self.inp = nn.Linear(x_dim + TIME_DIM + cond_dim, hidden)
        self.mid = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, x_dim)
        self.register_buffer("temb", time_embedding(torch.arange(steps)))  # one row per t
        if cond_dim:  # min-max to [-1, 1] as obs * scale + shift; constant dims get range 1
            span = obs_high - obs_low
            scale = 2 / torch.where(span > 1e-8, span, torch.ones_like(span))
            self.register_buffer("obs_scale", scale.float())  # buffers: a checkpoint carries them
            self.register_buffer("obs_shift", (-1 - obs_low * scale).float())

    def forward(self, x: torch.Tensor, t: torch.Tensor | int, obs: torch.Tensor | None = None):
        """t: one step per row, or one int for the whole batch (as the sampler passes it)."""
        parts = [x, self.temb[t].expand(len(x), -1)]
        if obs is not None:
            parts.append(obs * self.obs_scale + self.obs_shift)
        h = nn.functional.silu(self.inp(torch.cat(parts, dim=1)))
        return self.out(nn.functional.silu(self.mid(h)))


def diffusion_loss(model: Denoiser, x0: torch.Tensor, sched: Schedule,
                   gen: torch.Generator, obs: torch.Tensor | None = None) -> torch.Tensor:
    """Noise x0 to a random step, ask the model which noise was added (epsilon prediction)."""
    t = torch.randint(0, sched.steps, (len(x0),), generator=gen)
    noise = torch.randn(x0.shape, generator=gen)
    x_t = q_sample(x0, noise, sched.acp[t][:, None])
    return nn.functional.mse_loss(model(x_t, t, obs), noise)


@torch.inference_mode()
def p_sample_loop(model: Denoiser, sched: Schedule, noise: torch.Tensor,
                  obs: torch.Tensor | None = None, trace: list | None = None) -> torch.Tensor:
    """Ancestral DDPM sampling. `noise` (T+1, batch, x_dim) holds every random draw. The
    steps are t = T-1, ..., 0, so noise[0] ~ N(0, I) starts the loop as x_{T-1} (acp[T-1] is
    close to 0, not exactly: N(0, I) stands in for it); noise[k] is the z added at the k-th
    step. The last step (t = 0) adds none, so noise[T] is drawn and never used: the shape
    stays T+1 so that a caller's draws line up the same way for every T.
    Sampling is a deterministic function of `noise`, so a caller controls the randomness.
    `model(x, t, obs)` gets the step as one int for the whole batch."""
    # Plain Python floats for the per-step scalars: tensor ops on 0-d tensors cost
    # microseconds each, and this loop runs T times per sample.
    beta, acp, acp_prev, sigma = (v.tolist() for v in (sched.beta, sched.acp, sched.acp_prev,
                                                       sched.sigma))
    x = noise[0]
    for k, t in enumerate(reversed(range(sched.steps)), start=1):
        eps = model(x, t, obs)
        x0_hat = ((x - (1 - acp[t]) ** 0.5 * eps) / acp[t] ** 0.5).clamp(-X0_CLIP, X0_CLIP)
        if t > 0:
            x = posterior_mean(x, x0_hat, beta[t], acp[t], acp_prev[t]) + sigma[t] * noise[k]
        else:  # acp_prev = 1: the posterior mean is x0_hat (float32 rounding aside), no noise
            x = x0_hat
        if trace is not None:
            trace.append(x.clone())
    return x
# --- endregion: core ---


# --- region: toy ---
N_TOY = 2000
# Toy budget: the published 1500 iterations at lr 1e-3 left the ring blurred (ring_hit 0.30,
# indistinguishable from a Gaussian blob); 2000 at 3e-3 makes it crisp in about 2 s.
TOY_ITERS, TOY_LR, TOY_BATCH = 2000, 3e-3, 256


def make_ring(n: int, gen: torch.Generator) -> torch.Tensor:
    """Points on the unit circle, uniform angle, small radial jitter: infinitely many modes."""
    angle = torch.rand(n, generator=gen) * 2 * math.pi
    ring = torch.stack([angle.cos(), angle.sin()], dim=1)
    return ring + 0.03 * torch.randn(n, 2, generator=gen)


def ring_stats(points: torch.Tensor, sectors: int = 8, tol: float = 0.2) -> dict:
    """Mean radius, share of points on the ring (|r - 1| < tol), and how many of `sectors`
    equal angular sectors the on-ring points occupy (a sector counts with >= 1 % of points)."""
    points = torch.as_tensor(points, dtype=torch.float32)
    radius = points.norm(dim=1)
    on_ring = (radius - 1).abs() < tol
    angle = torch.atan2(points[on_ring, 1], points[on_ring, 0])
    sector = ((angle + math.pi) / (2 * math.pi) * sectors).long().clamp(max=sectors - 1)
    counts = torch.bincount(sector, minlength=sectors)
    return {"mean_radius": radius.mean().item(), "ring_hit": on_ring.float().mean().item(),
            "modes_covered": int((counts >= 0.01 * len(points)).sum())}


def fit_ring(model: nn.Module, loss_of, seed: int) -> list[float]:
    """Train `model` on minibatches of ring points; `loss_of(batch, gen)` defines the objective."""
    gen = torch.Generator().manual_seed(seed)
    ring = make_ring(N_TOY, gen)
    opt = Adam(model.parameters(), lr=TOY_LR)
    losses = []
    for _ in range(TOY_ITERS):
        loss = loss_of(ring[torch.randint(0, N_TOY, (TOY_BATCH,), generator=gen)], gen)
        opt.zero_grad()  # backward() adds into .grad: clear the last batch's gradients
        loss.backward()  # d loss / d parameter, for every parameter
        opt.step()       # Adam: move each parameter against its (rescaled) gradient
        losses.append(loss.item())
    return losses


def train_toy(args: Args, kind: str = "cosine") -> tuple[Denoiser, Schedule, list[float]]:
    """(a) A diffusion denoiser on the ring, no conditioning."""
    torch.manual_seed(args.seed)
    sched = make_schedule(args.denoising_steps, kind)
    model = Denoiser(2, args.model_dim, args.denoising_steps)
    losses = fit_ring(model, lambda batch, gen: diffusion_loss(model, batch, sched, gen), args.seed)
    return model, sched, losses


def train_regressor(args: Args) -> tuple[nn.Module, list[float]]:
    """(b) Same width, MSE from fresh noise to ring points. The input carries no information
    about *which* ring point, so the loss is minimised by the mean of the ring: its centre."""
    torch.manual_seed(args.seed)
    model = nn.Sequential(nn.Linear(2, args.model_dim), nn.SiLU(), nn.Linear(args.model_dim, 2))
    mse = lambda batch, gen: nn.functional.mse_loss(  # noqa: E731
        model(torch.randn(batch.shape, generator=gen)), batch)
    return model, fit_ring(model, mse, args.seed)


def sample_toy(model: Denoiser, sched: Schedule, n: int, seed: int,
               trace: list | None = None) -> torch.Tensor:
    noise = torch.randn(sched.steps + 1, n, 2, generator=torch.Generator().manual_seed(seed))
    return p_sample_loop(model, sched, noise, trace=trace)


def run_toy(args: Args, kind: str, recorder=None) -> dict:
    t0 = time.perf_counter()
    model, sched, losses = train_toy(args, kind)
    trace = [] if recorder else None
    diffusion = sample_toy(model, sched, N_TOY, args.seed + 1, trace)
    regressor, reg_losses = train_regressor(args)
    with torch.inference_mode():
        gen = torch.Generator().manual_seed(args.seed + 1)
        regress = regressor(torch.randn(N_TOY, 2, generator=gen))
    if recorder:  # the training ring is the first draw of the seeded generator in fit_ring
        ring = make_ring(N_TOY, torch.Generator().manual_seed(args.seed))
        recorder.ring({"target": ring, "diffusion": diffusion, "regression": regress}, sched, trace)
        recorder.losses({"toy_diffusion": losses, "toy_regressor": reg_losses}, per="iteration")
    out = {f"toy_diffusion_{k}": v for k, v in ring_stats(diffusion).items()}
    out |= {f"toy_regress_{k}": v for k, v in ring_stats(regress).items()}
    out["toy_final_loss"] = sum(losses[-100:]) / 100  # smoothed: the loss of one batch is noisy
    out["toy_regress_final_loss"] = sum(reg_losses[-100:]) / 100
    out["schedule_final_acp"] = sched.acp[-1].item()
    print(f"toy ({time.perf_counter() - t0:.1f} s): diffusion ring_hit "
          f"{out['toy_diffusion_ring_hit']:.2f}, modes {out['toy_diffusion_modes_covered']}/8; "
          f"regression radius {out['toy_regress_mean_radius']:.2f}")
    return out
# --- endregion: toy ---


# --- region: data ---
def load_demonstrations(args: Args, out: Path) -> dict:
    """Expert demonstrations, generated fresh every run and read back through LeRobotDataset.

    Never reuse a leftover folder: one made with other arguments would silently train the
    policy on the wrong data. Actions (std ~0.3) are standardised to zero mean and unit std,
    because the sampler starts from N(0, I); observations are min-max normalised in the model.
    """
    from reference.pusht.demos import load_demos, write_demos
    if not args.data:
        shutil.rmtree(out / "demos", ignore_errors=True)
        write_demos(out / "demos", args.num_demos, args.seed,
                    progress=lambda *done_total: progress("demos", *done_total))
    demos = load_demos(Path(args.data) if args.data else out / "demos")  # else: ValueError
    # LeRobot's layout: pusher (observation.state) + block, target (.environment_state)
    state = np.concatenate([demos["state"], demos["environment_state"]], 1)  # the env's 10
    obs, act = torch.from_numpy(state), torch.from_numpy(demos["action"])
    mean, std = act.mean(0), act.std(0)
    return {"obs": obs, "act": (act - mean) / std, "act_mean": mean, "act_std": std,
            "episodes": int(demos["episode_index"].max()) + 1}
# --- endregion: data ---

# --- region: train ---
def make_policy(args: Args, demos: dict, init_seed: int) -> Denoiser:
    torch.manual_seed(init_seed)
    obs = demos["obs"]
    return Denoiser(2, args.model_dim, args.denoising_steps, cond_dim=obs.shape[1],
                    obs_low=obs.min(0).values, obs_high=obs.max(0).values)


def train_policy(args: Args, demos: dict, sched: Schedule) -> tuple[Denoiser, list[float]]:
    """Behaviour cloning with one change: the loss is the diffusion loss on the (standardised)
    action, conditioned on the observation. Adam at a constant learning rate."""
    model = make_policy(args, demos, init_seed=args.seed)
    opt = Adam(model.parameters(), lr=args.lr)
    gen = torch.Generator().manual_seed(args.seed + 2)  # batch order and noise: its own stream
    obs, act = demos["obs"], demos["act"]
    epoch_losses = []
    for _ in progress_bar(range(args.epochs), "train", unit="epoch"):
        order, total = torch.randperm(len(obs), generator=gen), 0.0
        batches = order.split(args.batch_size)
        for idx in batches:
            loss = diffusion_loss(model, act[idx], sched, gen, obs[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item()
        epoch_losses.append(total / len(batches))
    return model.eval(), epoch_losses
# --- endregion: train ---


# --- region: eval ---
BATCH_BLOCK = 16  # see `sample_actions`


def wilson_interval(successes: int, n: int, z: float = 1.96) -> list[float]:
    """95 % Wilson score interval for a success rate: honest even at 0 or n successes."""
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def sample_actions(model: Denoiser, sched: Schedule, obs: torch.Tensor,
                   noise: torch.Tensor) -> torch.Tensor:
    """One reverse loop for a whole batch of episodes. Matrix-multiply kernels sum in a
    different order for tiny batches, so pad to whole blocks of 16 rows: each episode's
    numbers are then bit-for-bit the same whatever other episodes share its batch."""
    pad = -len(obs) % BATCH_BLOCK
    obs = torch.cat([obs, obs[:1].expand(pad, -1)])
    noise = torch.cat([noise, noise[:, :1].expand(-1, pad, -1)], dim=1)
    return p_sample_loop(model, sched, noise, obs)[:len(obs) - pad]


def evaluate(model: Denoiser, sched: Schedule, demos: dict, args: Args, episodes=None,
             on_step=None) -> dict:
    """Roll out every evaluation episode in lockstep: per control step, one batched reverse
    loop for all episodes still running. Each episode draws its sampler noise from its own
    seeded generator, so the trained and the untrained policy see exactly the same noise."""
    from reference.pusht import PushTEnv
    episodes = list(range(args.eval_episodes)) if episodes is None else list(episodes)
    seeds = [10_000 + args.seed + e for e in episodes]  # demos use seed + i: disjoint
    envs = [PushTEnv() for _ in seeds]
    obs = np.stack([env.reset(s) for env, s in zip(envs, seeds, strict=True)])
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    returns, success = np.zeros(len(seeds)), np.zeros(len(seeds), dtype=bool)
    running = list(range(len(seeds)))
    control_steps = progress_bar(range(PushTEnv.MAX_STEPS), "eval", unit="control step")
    for step in control_steps:
        if not running:  # every episode has ended (tested first, so the bar counts every step)
            break
        draws = [torch.randn(sched.steps + 1, 2, generator=gens[i]) for i in running]
        noise = torch.stack(draws, dim=1)
        action = sample_actions(model, sched, torch.from_numpy(obs[running]), noise)
        action = (action * demos["act_std"] + demos["act_mean"]).clamp(-1, 1).numpy()
        still = []
        for i, a in zip(running, action, strict=True):
            obs[i], reward, done, info = envs[i].step(a)
            returns[i] += reward
            success[i] = info["success"]
            if on_step:
                on_step(episodes[i], step, envs[i])
            if not done:
                still.append(i)
        running = still
        control_steps.set_postfix_str(f"{len(running)} episodes running")
    wins = int(success.sum())
    return {"success_rate": wins / len(seeds), "success_ci95": wilson_interval(wins, len(seeds)),
            "mean_return": float(returns.mean()), "episode_success": success.tolist()}
# --- endregion: eval ---


# --- region: report ---
def run_policy(args: Args, out: Path, kind: str, recorder) -> dict:
    """data -> train -> eval: the trained policy against an untrained one of the same shape."""
    demos = load_demonstrations(args, out)
    sched = make_schedule(args.denoising_steps, kind)
    t0 = time.perf_counter()
    policy, losses = train_policy(args, demos, sched)
    print(f"train ({time.perf_counter() - t0:.1f} s): final loss {losses[-1]:.3f}")
    if recorder:
        recorder.losses({"policy": losses}, per="epoch")
    t0 = time.perf_counter()
    trained = evaluate(policy, sched, demos, args, on_step=recorder and recorder.rollout)
    untrained = evaluate(make_policy(args, demos, init_seed=args.seed + 3), sched, demos, args)
    print(f"eval ({time.perf_counter() - t0:.1f} s): success {trained['success_rate']:.0%} "
          f"trained vs {untrained['success_rate']:.0%} untrained")
    return {"demo_episodes": demos["episodes"], "demo_frames": len(demos["obs"]),
            "final_train_loss": losses[-1], **trained,
            **{f"baseline_{k}": v for k, v in untrained.items()}}


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    start = time.perf_counter()
    torch.set_num_threads(1)  # tiny models: one thread is faster and bit-reproducible
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recorder = plumbing.RunRecord(out, rerun=args.rerun)  # losses, pictures (and --rerun's .rrd)
    kind = "wrong_schedule" if args.break_mode == "wrong_schedule" else "cosine"
    config = {f.name: getattr(args, f.name) for f in dataclasses.fields(Args)
              if f.name not in ("out", "data", "device", "rerun")}
    metrics = {"config": config, **run_toy(args, kind, recorder)}
    if not args.toy_only:
        metrics |= run_policy(args, out, kind, recorder)
    metrics["provenance"] = plumbing.provenance(Path(__file__), time.perf_counter() - start)
    written = recorder.write()  # losses.json, losses.svg, ring.svg; then metrics.json, last
    plumbing.write_json_atomic(out / "metrics.json", metrics)  # sorted, rounded, all or nothing
    print(f"wrote {out / 'metrics.json'} ({metrics['provenance']['wall_time_s']} s) and "
          f"{', '.join(path.name for path in written)}")
    print("pictures to open: " + "  ".join(str(p) for p in written if p.suffix == ".svg"))
    return metrics


if __name__ == "__main__":
    # No cycle collector: it would walk the ~400k objects torch and lerobot create on import
    # over and over (0.5 s of a short run), to free a few thousand (measured). At exit,
    # freeze() spares the interpreter a last sweep over all of them (0.7 s more).
    gc.disable()
    try:
        main()
    except ValueError as err:  # e.g. --data is not a dataset: one clear line, no traceback
        sys.exit(f"error: {err}")
    except KeyboardInterrupt:
        plumbing.close_progress()  # a bar left open would swallow the start of the next line
        print("interrupted: no metrics.json was written", file=sys.stderr)
        sys.exit(130)
    gc.freeze()
# --- endregion: report ---
