"""Figure data for the chapter page, from the reference code, at several seeds.

    python -m reference.figures                 # both files, seeds 0-4 (several minutes)
    python -m reference.figures --only ring     # or --only pusht; --seeds 0,1 for a quick look

Writes chapter/figures/ring.json and chapter/figures/pusht.json. Each holds

- the page's pictures at the first seed: ring samples (target, regression, diffusion at 2, 10
  and 100 denoising steps) and recorded PushT rollouts at 2, 10 and 100 steps, all from the
  same held-out start;
- `seeds`: the statistics of every run at every seed, the evidence the page's claims are
  checked against (`python -m site_render check` evaluates them over all seeds);
- `across` (ring) and `pooled` (PushT): ranges over the seeds, and success counts pooled over
  all held-out episodes with their 95 % Wilson interval;
- its provenance: the fingerprints of the code that produced it, library versions, the command
  and the seeds. `check` compares the fingerprints with the current code: stale figures fail CI.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

import torch

from reference import diffusion as ref
from reference.atomic import write_text_atomic
from site_render.project import (  # ROOT: the course checkout, decided in graders/metadata.py
    ROOT,
    figure_identity,
    load_chapter,
    root_problem,
)

COMMAND = "python -m reference.figures"
SEEDS = (0, 1, 2, 3, 4)
STEPS = (2, 10, 100)        # the page's denoising-steps controls (ring and PushT)
KEPT_POINTS = 300           # per cloud on the page; the statistics use all N_TOY samples
BLOB_SIGMA = 0.7            # the isotropic Gaussian that fools the mean radius
WIDE_DIM = 512              # the wider regressor: capacity is not what it lacks
SHOWN_RULE = ("the first held-out episode the full-step policy solves (episode 0 if it solves "
              "none); the 2- and 10-step policies start from the same pose and see the same "
              "seed")


def _round(value: float, digits: int = 4) -> float:
    return float(round(value, digits))


def _stats(points: torch.Tensor) -> dict:
    stats = ref.ring_stats(points)
    return {"mean_radius": _round(stats["mean_radius"]), "ring_hit": _round(stats["ring_hit"]),
            "modes_covered": int(stats["modes_covered"]), "n_samples": len(points)}


def _points(points: torch.Tensor) -> list[list[float]]:
    kept = points[:KEPT_POINTS].tolist()  # samples are i.i.d., so the first 300 are a fair subset
    return [[_round(x, 3), _round(y, 3)] for x, y in kept]


def _smoothed(losses: list[float]) -> float:
    return _round(sum(losses[-100:]) / len(losses[-100:]))  # as run_toy: one batch is noisy


def _regress(args: ref.Args, seed: int) -> tuple[torch.Tensor, list[float]]:
    regressor, losses = ref.train_regressor(args)
    with torch.inference_mode():
        noise = torch.randn(ref.N_TOY, 2, generator=torch.Generator().manual_seed(seed + 1))
        return regressor(noise), losses


def ring_seed(seed: int) -> tuple[dict, dict]:
    """One seed of the toy exactly as `reference/diffusion.py --toy-only` runs it (train_toy,
    then samples drawn with seed + 1), once per step count. Returns (statistics, clouds)."""
    base = ["--seed", str(seed), "--toy-only"]
    clouds = {"target": ref.make_ring(ref.N_TOY, torch.Generator().manual_seed(seed))}
    stats = {"target": _stats(clouds["target"])}
    clouds["regression"], losses = _regress(ref.parse_args(base), seed)
    stats["regression"] = {**_stats(clouds["regression"]), "final_loss": _smoothed(losses),
                           "model_dim": ref.parse_args(base).model_dim}
    wide, losses = _regress(ref.parse_args(base + ["--model_dim", str(WIDE_DIM)]), seed)
    stats["regression_wide"] = {**_stats(wide), "final_loss": _smoothed(losses),
                                "model_dim": WIDE_DIM}
    # The blob: what a metric that looks only at the radius cannot tell from a ring.
    blob = BLOB_SIGMA * torch.randn(ref.N_TOY, 2,
                                    generator=torch.Generator().manual_seed(10_000 + seed))
    stats["blob"] = {**_stats(blob), "sigma": BLOB_SIGMA}
    stats["diffusion"] = {}
    for steps in STEPS:
        t0 = time.perf_counter()
        args = ref.parse_args(base + ["--denoising_steps", str(steps)])
        model, sched, losses = ref.train_toy(args)
        clouds[f"steps_{steps}"] = ref.sample_toy(model, sched, ref.N_TOY, seed + 1)
        stats["diffusion"][f"steps_{steps}"] = {**_stats(clouds[f"steps_{steps}"]),
                                                "denoising_steps": steps,
                                                "final_loss": _smoothed(losses)}
        print(f"  ring seed {seed}, {steps} steps: {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)
    # Break it: the linear schedule whose alpha-bar never nears 0.
    args = ref.parse_args(base + ["--break", "wrong_schedule"])
    model, sched, losses = ref.train_toy(args, "wrong_schedule")
    stats["wrong_schedule"] = {**_stats(ref.sample_toy(model, sched, ref.N_TOY, seed + 1)),
                               "denoising_steps": args.denoising_steps,
                               "final_loss": _smoothed(losses),
                               "final_acp": _round(sched.acp[-1].item())}
    return stats, clouds


def _across(records: list[dict]) -> dict:
    """The same nesting as one seed's record, every number replaced by [min, max] over seeds."""
    first = records[0]
    out = {}
    for key, value in first.items():
        if isinstance(value, dict):
            out[key] = _across([r[key] for r in records])
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            values = [r[key] for r in records]
            out[key] = [min(values), max(values)]
    return out


def ring_figure(seeds: list[int]) -> dict:
    per_seed, pictures = {}, None
    for seed in seeds:
        per_seed[str(seed)], clouds = ring_seed(seed)
        if pictures is None:  # the panel draws the first seed
            pictures = {name: _points(cloud) for name, cloud in clouds.items()}
    first = per_seed[str(seeds[0])]
    out = {"target": {**first["target"], "points": pictures["target"]},
           "regression": {**first["regression"], "points": pictures["regression"]},
           "diffusion": {k: {**v, "points": pictures[k]} for k, v in first["diffusion"].items()},
           "wrong_schedule": first["wrong_schedule"],
           "seeds": per_seed, "across": _across(list(per_seed.values()))}
    out["config"] = {"model_dim": ref.parse_args([]).model_dim, "wide_model_dim": WIDE_DIM,
                     "n_toy": ref.N_TOY, "toy_iters": ref.TOY_ITERS, "toy_lr": ref.TOY_LR,
                     "toy_batch": ref.TOY_BATCH, "kept_points": KEPT_POINTS,
                     "steps": list(STEPS), "seeds": list(seeds), "picture_seed": seeds[0],
                     "sample_seed": "seed + 1", "blob_sigma": BLOB_SIGMA}
    return out


# ---------------------------------------------------------------- PushT
def _pusht_geometry(env) -> dict:
    import mujoco

    from reference.pusht import env as pusht_env
    model = env.model
    wall = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wall_px")
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    return {"bar": list(pusht_env.BAR), "stem": list(pusht_env.STEM),
            "pusher_radius": pusht_env.PUSHER_RADIUS,
            "wall": _round(float(model.geom_pos[wall][0] - model.geom_size[wall][0])),
            "table": _round(float(model.geom_size[table][0])),
            "pos_tol": env.POS_TOL, "ang_tol": env.ANG_TOL, "control_hz": env.CONTROL_HZ,
            "max_steps": env.MAX_STEPS}


def _pose_rows(frames: list[dict], key: str) -> list[list[float]]:
    return [[_round(v) for v in frame[key]] for frame in frames]


def _outcome(result: dict, steps: int, loss: float | None) -> dict:
    wins = int(sum(result["episode_success"]))
    out = {"denoising_steps": steps, "success_rate": _round(result["success_rate"]),
           "success_ci95": [_round(v) for v in result["success_ci95"]],
           "mean_return": _round(result["mean_return"], 3),
           "episodes": len(result["episode_success"]), "successes": wins,
           "episode_success": [bool(s) for s in result["episode_success"]],
           "episode_return_sum": _round(result["mean_return"] * len(result["episode_success"]),
                                        3)}
    if loss is not None:
        out["final_train_loss"] = _round(loss)
    return out


def pusht_seed(seed: int, record: bool) -> tuple[dict, dict]:
    """At one seed: demonstrations, then the policy trained and sampled with 2, 10 and 100
    steps and the untrained one of run_policy (100 steps, init seed + 3), every held-out
    episode. With `record`, every episode's poses too. Returns (outcomes, recordings)."""
    from reference.pusht import PushTEnv
    with tempfile.TemporaryDirectory() as tmp:
        full_args = ref.parse_args(["--seed", str(seed), "--out", tmp])
        demos = ref.load_demonstrations(full_args, Path(tmp))
    episodes = list(range(full_args.eval_episodes))
    env, starts = PushTEnv(), {}
    for e in episodes:  # evaluate() seeds held-out episode e with 10_000 + seed + e (SPEC §2)
        env.reset(10_000 + seed + e)
        starts[e] = env.poses()
    outcomes, recordings = {}, {}
    for steps in STEPS:
        t0 = time.perf_counter()
        args = ref.parse_args(["--seed", str(seed), "--denoising_steps", str(steps)])
        sched = ref.make_schedule(steps)
        policy, losses = ref.train_policy(args, demos, sched)
        frames = {e: [starts[e]] for e in episodes}

        def on_step(episode, step, env, frames=frames):
            frames[episode].append(env.poses())  # after each control step, as evaluate calls it
        result = ref.evaluate(policy, sched, demos, args, episodes=episodes,
                              on_step=on_step if record else None)
        outcomes[f"steps_{steps}"] = _outcome(result, steps, losses[-1])
        recordings[f"steps_{steps}"] = frames
        print(f"  pusht seed {seed}, {steps} steps: {time.perf_counter() - t0:.1f} s, "
              f"success {result['success_rate']:.0%}", file=sys.stderr, flush=True)
        if steps == full_args.denoising_steps:  # run_policy's baseline, same shape and noise
            untrained = ref.make_policy(args, demos, init_seed=seed + 3)
            result = ref.evaluate(untrained, sched, demos, args, episodes=episodes)
            outcomes["untrained"] = _outcome(result, steps, None)
    return outcomes, recordings


def _pooled(per_seed: dict) -> dict:
    out = {}
    for key in next(iter(per_seed.values())):
        runs = [s[key] for s in per_seed.values()]
        wins, n = sum(r["successes"] for r in runs), sum(r["episodes"] for r in runs)
        out[key] = {"successes": wins, "episodes": n, "success_rate": _round(wins / n),
                    "success_ci95": [_round(v) for v in ref.wilson_interval(wins, n)],
                    "mean_return": _round(sum(r["episode_return_sum"] for r in runs) / n, 3),
                    "success_rate_range": [min(r["success_rate"] for r in runs),
                                           max(r["success_rate"] for r in runs)],
                    "seeds": len(runs)}
    return out


def pusht_figure(seeds: list[int]) -> dict:
    from reference.pusht import PushTEnv
    per_seed, recordings = {}, None
    for seed in seeds:
        outcomes, frames = pusht_seed(seed, record=recordings is None)
        per_seed[str(seed)] = outcomes
        if recordings is None:
            recordings = frames
    first = per_seed[str(seeds[0])]
    full = f"steps_{ref.parse_args([]).denoising_steps}"
    solved = first[full]["episode_success"]
    shown = solved.index(True) if any(solved) else 0
    policies = {}
    for key in (f"steps_{s}" for s in STEPS):
        frames = recordings[key][shown]
        block, target = frames[-1]["block"], frames[-1]["target"]
        yaw_err = abs((block[2] - target[2] + math.pi) % (2 * math.pi) - math.pi)
        policies[key] = {**first[key], "rollout": {
            "success": first[key]["episode_success"][shown], "control_steps": len(frames) - 1,
            "final_pos_err": _round(math.hypot(block[0] - target[0], block[1] - target[1])),
            "final_yaw_err": _round(yaw_err),
            "block": _pose_rows(frames, "block"), "pusher": _pose_rows(frames, "pusher"),
            "target": _pose_rows(frames, "target")}}
    policies["untrained"] = first["untrained"]
    default = ref.parse_args([])
    seed0 = seeds[0]
    return {"geometry": _pusht_geometry(PushTEnv()),
            "shown_episode": {"episode": shown, "seed": 10_000 + seed0 + shown,
                              "rule": SHOWN_RULE, "run_seed": seed0},
            "config": {**{k: getattr(default, k) for k in
                          ("model_dim", "epochs", "num_demos", "eval_episodes", "lr")},
                       "seeds": list(seeds), "steps": list(STEPS), "full_steps": full},
            "policies": policies, "seeds": per_seed, "pooled": _pooled(per_seed)}


def _versions() -> dict:
    out = {"python": platform.python_version(), "torch": torch.__version__,
           "machine": platform.machine()}
    for package in ("numpy", "mujoco", "lerobot"):
        try:
            out[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            out[package] = "absent"
    return out


def _dump(data: dict) -> str:
    text = json.dumps(data, indent=2, sort_keys=True)
    # One line per point, pose or short list: the files stay readable and their diffs short.
    return re.sub(r"\[\s+([-0-9.e,\strufals]+?)\s+\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]",
                  text) + "\n"


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers: {text!r}"
                                         ) from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"at least one seed, none twice: {text!r}")
    return seeds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("ring", "pusht"), help="write only this figure file")
    parser.add_argument("--seeds", type=_seed_list, default=list(SEEDS),
                        help="comma-separated seeds; the first one is drawn (default 0,1,2,3,4)")
    opts = parser.parse_args(argv)
    if problem := root_problem(ROOT, "chapter/chapter.toml"):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # as the reference's main(): bit-reproducible on one machine
    chapter = load_chapter(ROOT)
    makers = {"ring": ring_figure, "pusht": pusht_figure}
    for name in [opts.only] if opts.only else list(makers):
        t0 = time.perf_counter()
        identity = figure_identity(chapter, name)
        data = makers[name](opts.seeds)
        if figure_identity(chapter, name) != identity:
            print(f"error: the code changed while {name} was being generated; run `{COMMAND}` "
                  "again once the edit is done", file=sys.stderr)
            return 1
        command = COMMAND + (f" --only {name}" if opts.only else "") + \
            (f" --seeds {','.join(map(str, opts.seeds))}" if opts.seeds != list(SEEDS) else "")
        data["provenance"] = {"command": command, "seed": opts.seeds[0], "seeds": opts.seeds,
                              "versions": _versions(),
                              "wall_time_s": round(time.perf_counter() - t0, 1), **identity}
        path = chapter.path(chapter.figure_rel(name))
        write_text_atomic(path, _dump(data))
        print(f"wrote {path.relative_to(ROOT)} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
