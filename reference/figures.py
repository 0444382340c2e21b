"""Figure data for the chapter page, from the reference code at seed 0.

    python -m reference.figures            # both files, about a minute on one CPU core
    python -m reference.figures --only ring

Writes chapter/figures/ring.json (ring samples: target, regression, diffusion at 2, 10 and 100
denoising steps) and chapter/figures/pusht.json (recorded PushT rollouts of the trained policy
at the full step count and at 2 steps). Each file carries its provenance: the fingerprints of
the code that produced it, library versions, the command and the seed. `python -m site_render
check` compares those fingerprints with the current code, so stale figures fail CI.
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
from site_render.project import figure_identity, load_chapter, write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m reference.figures"
RING_STEPS = (2, 10, 100)  # the page's denoising-steps control
KEPT_POINTS = 300          # per cloud on the page; the statistics use all N_TOY samples
SHOWN_RULE = ("the first held-out episode the full-step policy solves (episode 0 if it solves "
              "none); the 2-step policy starts from the same pose and sees the same seed")


def _round(value: float, digits: int = 4) -> float:
    return float(round(value, digits))


def _cloud(points: torch.Tensor) -> dict:
    stats = ref.ring_stats(points)
    kept = points[:KEPT_POINTS].tolist()  # samples are i.i.d., so the first 300 are a fair subset
    return {"mean_radius": _round(stats["mean_radius"]), "ring_hit": _round(stats["ring_hit"]),
            "modes_covered": int(stats["modes_covered"]), "n_samples": len(points),
            "points": [[_round(x, 3), _round(y, 3)] for x, y in kept]}


def _smoothed(losses: list[float]) -> float:
    return _round(sum(losses[-100:]) / len(losses[-100:]))  # as run_toy: one batch is noisy


def ring_figure(seed: int) -> dict:
    """The toy exactly as `reference/diffusion.py --toy-only` runs it (train_toy, then samples
    drawn with seed + 1), once per step count; the regressor does not depend on the steps."""
    base = ["--seed", str(seed), "--toy-only"]
    target = ref.make_ring(ref.N_TOY, torch.Generator().manual_seed(seed))  # train_toy's data
    regressor, reg_losses = ref.train_regressor(ref.parse_args(base))
    with torch.inference_mode():
        noise = torch.randn(ref.N_TOY, 2, generator=torch.Generator().manual_seed(seed + 1))
        regress = regressor(noise)
    out = {"target": _cloud(target),
           "regression": {**_cloud(regress), "final_loss": _smoothed(reg_losses)},
           "diffusion": {}}
    for steps in RING_STEPS:
        t0 = time.perf_counter()
        args = ref.parse_args(base + ["--denoising_steps", str(steps)])
        model, sched, losses = ref.train_toy(args)
        samples = ref.sample_toy(model, sched, ref.N_TOY, seed + 1)
        out["diffusion"][f"steps_{steps}"] = {**_cloud(samples), "denoising_steps": steps,
                                              "final_loss": _smoothed(losses)}
        print(f"  ring, {steps} steps: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    # Break it: the linear schedule whose alpha-bar never nears 0 (statistics only, no cloud).
    args = ref.parse_args(base + ["--break", "wrong_schedule"])
    model, sched, losses = ref.train_toy(args, "wrong_schedule")
    stats = _cloud(ref.sample_toy(model, sched, ref.N_TOY, seed + 1))
    del stats["points"]
    out["wrong_schedule"] = {**stats, "denoising_steps": args.denoising_steps,
                             "final_loss": _smoothed(losses),
                             "final_acp": _round(sched.acp[-1].item())}
    out["config"] = {"model_dim": args.model_dim, "n_toy": ref.N_TOY, "toy_iters": ref.TOY_ITERS,
                     "toy_lr": ref.TOY_LR, "toy_batch": ref.TOY_BATCH, "kept_points": KEPT_POINTS,
                     "steps": list(RING_STEPS), "sample_seed": seed + 1}
    return out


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


def pusht_figure(seed: int) -> dict:
    """Train the policy at the default step count and with `--break few_steps` (2 steps, for
    training and sampling) on the same demonstrations; roll out every held-out episode and keep
    the recording of one, the same episode for both."""
    from reference.pusht import PushTEnv
    with tempfile.TemporaryDirectory() as tmp:
        full_args = ref.parse_args(["--seed", str(seed), "--out", tmp])
        t0 = time.perf_counter()
        demos = ref.load_demonstrations(full_args, Path(tmp))
        print(f"  demos: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    env = PushTEnv()
    episodes = list(range(full_args.eval_episodes))
    starts = {}
    for e in episodes:  # evaluate() seeds held-out episode e with 10_000 + seed + e (SPEC §2)
        env.reset(10_000 + seed + e)
        starts[e] = env.poses()
    policies, recordings = {}, {}
    for label, extra in (("full", []), ("few_steps", ["--break", "few_steps"])):
        t0 = time.perf_counter()
        args = ref.parse_args(["--seed", str(seed)] + extra)
        sched = ref.make_schedule(args.denoising_steps)
        policy, losses = ref.train_policy(args, demos, sched)
        frames = recordings[label] = {e: [starts[e]] for e in episodes}

        def record(episode, step, env, frames=frames):
            frames[episode].append(env.poses())  # after each control step, as evaluate calls it
        result = ref.evaluate(policy, sched, demos, args, episodes=episodes, on_step=record)
        policies[label] = {
            "denoising_steps": args.denoising_steps, "final_train_loss": _round(losses[-1]),
            "success_rate": _round(result["success_rate"]),
            "success_ci95": [_round(v) for v in result["success_ci95"]],
            "mean_return": _round(result["mean_return"], 3), "episodes": len(episodes),
            "successes": int(sum(result["episode_success"])),
            "episode_success": [bool(s) for s in result["episode_success"]]}
        print(f"  pusht, {label} ({args.denoising_steps} steps): {time.perf_counter() - t0:.1f} s, "
              f"success {result['success_rate']:.0%}", file=sys.stderr)
    solved = policies["full"]["episode_success"]
    shown = solved.index(True) if any(solved) else 0
    for label, policy in policies.items():
        frames = recordings[label][shown]
        block, target = frames[-1]["block"], frames[-1]["target"]
        yaw_err = abs((block[2] - target[2] + math.pi) % (2 * math.pi) - math.pi)
        policy["rollout"] = {
            "success": policy["episode_success"][shown], "control_steps": len(frames) - 1,
            "final_pos_err": _round(math.hypot(block[0] - target[0], block[1] - target[1])),
            "final_yaw_err": _round(yaw_err),
            "block": _pose_rows(frames, "block"), "pusher": _pose_rows(frames, "pusher"),
            "target": _pose_rows(frames, "target")}
    return {"geometry": _pusht_geometry(env),
            "shown_episode": {"episode": shown, "seed": 10_000 + seed + shown, "rule": SHOWN_RULE},
            "config": {k: getattr(full_args, k) for k in
                       ("seed", "model_dim", "epochs", "num_demos", "eval_episodes", "lr")},
            "policies": policies}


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
    # One line per point or pose: the files stay readable and their diffs short.
    return re.sub(r"\[\s+([-0-9.e,\s]+?)\s+\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]",
                  text) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("ring", "pusht"), help="write only this figure file")
    parser.add_argument("--seed", type=int, default=0, help="seed of every run (the page uses 0)")
    opts = parser.parse_args(argv)
    torch.set_num_threads(1)  # as the reference's main(): bit-reproducible on one machine
    chapter = load_chapter(ROOT)
    makers = {"ring": ring_figure, "pusht": pusht_figure}
    for name in [opts.only] if opts.only else list(makers):
        t0 = time.perf_counter()
        identity = figure_identity(chapter, name)
        data = makers[name](opts.seed)
        if figure_identity(chapter, name) != identity:
            print(f"error: the code changed while {name} was being generated; run `{COMMAND}` "
                  "again once the edit is done", file=sys.stderr)
            return 1
        command = COMMAND + (f" --only {name}" if opts.only else "") + \
            (f" --seed {opts.seed}" if opts.seed else "")
        data["provenance"] = {"command": command, "seed": opts.seed, "versions": _versions(),
                              "wall_time_s": round(time.perf_counter() - t0, 1), **identity}
        path = chapter.path(chapter.figure_rel(name))
        write_text_atomic(path, _dump(data))
        print(f"wrote {path.relative_to(ROOT)} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
