"""Expert demonstrations for PushT, stored and read back as a LeRobotDataset (v3.0).

    python -m reference.pusht.demos --episodes N --seed S --out DIR

lerobot (and through it torch, datasets, huggingface_hub) is imported lazily inside the
functions that need it, after forcing the hub offline, so ``import reference.pusht`` stays
light and nothing here ever reaches the network.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from reference.pusht.env import PushTEnv
from reference.pusht.expert import expert_action

REPO_ID = "local/pusht_expert"
TASK = "push the T-shaped block onto the target pose"
ARGS_FILE = "z2r_demo_args.json"
# No videos are stored; naming a backend only stops lerobot probing for (and warning
# about) torchcodec.
VIDEO_BACKEND = "pyav"
LEROBOT_INSTALL = ("install it without its dependencies (its torch pins conflict with ours; "
                   "lock-overrides.txt): pip install --no-deps lerobot==0.4.4")
GENERATE_HINT = "python -m reference.pusht.demos --episodes N --seed S --out DIR"
# The layout of LeRobot's state-only PushT (lerobot/pusht_keypoints): the agent's own state apart
# from the environment's, and per frame what the action led to (next.*). Our environment state
# is the block's pose and the target's (theirs: the T's keypoints). Side by side, the two states
# are the env's 10-number observation, in its order (OBS_NAMES).
STATE_NAMES = ["pusher_x", "pusher_y"]
ENV_STATE_NAMES = [
    "tee_x", "tee_y", "tee_sin", "tee_cos", "target_x", "target_y", "target_sin", "target_cos",
]  # fmt: skip
OBS_NAMES = STATE_NAMES + ENV_STATE_NAMES
ACTION_NAMES = ["pusher_vx", "pusher_vy"]
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (2,), "names": STATE_NAMES},
    "observation.environment_state": {
        "dtype": "float32", "shape": (8,), "names": ENV_STATE_NAMES,
    },
    "action": {"dtype": "float32", "shape": (2,), "names": ACTION_NAMES},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
}
N_STATE = len(STATE_NAMES)


def rollout_expert(seed: int, noise: float = 0.0) -> dict:
    """One expert episode on ``PushTEnv().reset(seed)``.

    Returns ``obs`` (n, 10) float32 (the observation each action was chosen from),
    ``action`` (n, 2) float32, what each action led to: ``next_reward`` (n,) float32,
    ``next_done`` and ``next_success`` (n,) bool, and ``success`` bool, ``length`` n and
    ``return`` (sum of rewards). Action noise, if any, comes from its own generator seeded
    by ``seed``.
    """
    env = PushTEnv()
    obs = env.reset(seed)
    rng = np.random.Generator(np.random.PCG64([seed, 1])) if noise > 0.0 else None
    all_obs, all_act, rewards, dones, wins = [], [], [], [], []
    total, info, done = 0.0, {"success": False}, False
    while not done:
        action = expert_action(obs, rng, noise)
        all_obs.append(obs)
        all_act.append(action)
        obs, reward, done, info = env.step(action)
        total += reward
        rewards.append(reward)
        dones.append(done)
        wins.append(info["success"])
    return {
        "obs": np.stack(all_obs).astype(np.float32),
        "action": np.stack(all_act).astype(np.float32),
        "next_reward": np.array(rewards, dtype=np.float32),
        "next_done": np.array(dones, dtype=bool),
        "next_success": np.array(wins, dtype=bool),
        "success": bool(info["success"]),
        "length": len(all_act),
        "return": float(total),
    }


@contextlib.contextmanager
def _offline_lerobot() -> Iterator[type]:
    """Import LeRobotDataset offline, with a private throw-away ``datasets`` cache.

    ``datasets`` converts parquet files into Arrow files under its cache folder; pointing
    that at a fresh temporary folder means a reload never depends on (or is fooled by) a
    cache left from an earlier dataset at the same path, and nothing lands in ~/.cache.
    Inside the block, lerobot skips its image embedding for episodes without images.
    """
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
    import datasets
    import datasets.config
    try:
        from lerobot.datasets import lerobot_dataset
    except ModuleNotFoundError as err:
        if not (err.name or "").startswith("lerobot"):
            raise
        # `pip install .` cannot bring lerobot (its torch pins conflict with ours): say how.
        raise ValueError(f"lerobot is not installed; {LEROBOT_INSTALL}") from None

    saved = datasets.config.HF_DATASETS_CACHE, lerobot_dataset.embed_images
    bars_were_on = not datasets.utils.are_progress_bars_disabled()
    with tempfile.TemporaryDirectory(prefix="z2r-hf-datasets-") as cache:
        datasets.config.HF_DATASETS_CACHE = Path(cache)
        datasets.utils.disable_progress_bars()  # one "Map" bar per saved episode otherwise
        lerobot_dataset.embed_images = _embed_images_if_any(saved[1])
        try:
            with warnings.catch_warnings():
                # lerobot's stats histogram of the bool next.* columns, once per episode
                warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
                yield lerobot_dataset.LeRobotDataset
        finally:
            datasets.config.HF_DATASETS_CACHE, lerobot_dataset.embed_images = saved
            if bars_were_on:
                datasets.utils.enable_progress_bars()


def _embed_images_if_any(embed_images: Callable) -> Callable:
    """lerobot's ``embed_images``, skipped for an episode that holds no images.

    ``save_episode`` always runs it, and it maps a schema conversion over every frame one
    by one: 0.9 s of writing 30 state-only episodes (half the writer's time, measured)
    for a step that changes no stored value. With an image feature it runs as usual.
    """
    import datasets

    def embed(dataset):
        if any(isinstance(f, datasets.Image) for f in dataset.features.values()):
            return embed_images(dataset)
        return dataset

    return embed


def _store_scalars_flat(ds) -> None:
    """Let ``ds`` store its one-number features (next.*) under numpy 2.4.

    lerobot 0.4.4 keeps such a feature as an (n, 1) array and hands each row to ``datasets``,
    whose scalar column encoder calls ``float()`` on it; numpy 2.4 refuses ``float()`` of a
    1-d array ("only 0-dimensional arrays can be converted"). Handing over the (n,) column
    instead stores exactly the scalars lerobot means to store (its stats see the (n, 1) form).
    """
    save = ds._save_episode_data
    flat = [key for key, spec in FEATURES.items() if tuple(spec["shape"]) == (1,)]

    def save_flat(episode_buffer: dict) -> dict:
        for key in flat:
            episode_buffer[key] = np.asarray(episode_buffer[key]).reshape(-1)
        return save(episode_buffer)

    ds._save_episode_data = save_flat


def write_demos(
    out_dir: str | os.PathLike,
    episodes: int,
    seed: int,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write ``episodes`` expert episodes (episode i from seed ``seed + i``) to ``out_dir``.

    Every episode is stored, successful or not; ``z2r_demo_args.json`` in the dataset
    folder records the arguments and the expert's success count. The dataset is built in
    a temporary sibling folder and renamed into place, so an interrupted run leaves
    nothing under ``out_dir``. Raises FileExistsError if ``out_dir`` already exists.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    out = Path(out_dir)
    if out.exists():
        raise FileExistsError(
            f"{out} already exists; delete it (or choose another folder) to write new demos"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    successes, frames = 0, 0
    ds = None
    try:
        with _offline_lerobot() as LeRobotDataset:
            ds = LeRobotDataset.create(
                repo_id=REPO_ID,
                fps=PushTEnv.CONTROL_HZ,
                features=FEATURES,
                root=tmp,
                robot_type="pusher_2d",
                use_videos=False,
                video_backend=VIDEO_BACKEND,
            )
            _store_scalars_flat(ds)
            for i in range(episodes):
                ep = rollout_expert(seed + i)
                for t in range(ep["length"]):
                    ds.add_frame(_frame(ep, t))
                ds.save_episode()
                successes += ep["success"]
                frames += ep["length"]
                if progress is not None:
                    progress(i + 1, episodes)
            ds.finalize()
        args = {
            "episodes": episodes,
            "seed": seed,
            "expert_successes": successes,
            "frames": frames,
            "repo_id": REPO_ID,
        }
        (tmp / ARGS_FILE).write_text(json.dumps(args, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, out)
    except BaseException:
        # Close lerobot's writers first: left open, they flush buffered episode metadata
        # when garbage-collected, re-creating the folder we are about to remove.
        if ds is not None:
            with contextlib.suppress(Exception):
                ds.finalize()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _frame(episode: dict, t: int) -> dict:
    """Frame ``t`` of a ``rollout_expert`` episode, in FEATURES' layout (dtypes and shapes
    exactly as LeRobotDataset checks them)."""
    obs = episode["obs"][t]
    return {
        "observation.state": obs[:N_STATE].copy(),
        "observation.environment_state": obs[N_STATE:].copy(),
        "action": episode["action"][t],
        "next.reward": episode["next_reward"][t : t + 1].copy(),
        "next.done": episode["next_done"][t : t + 1].copy(),
        "next.success": episode["next_success"][t : t + 1].copy(),
        "task": TASK,
    }


def read_demo_args(root: str | os.PathLike) -> dict | None:
    """The arguments a dataset was written with, or None if it carries no record."""
    path = Path(root) / ARGS_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _not_a_dataset(root: Path, why: str) -> ValueError:
    return ValueError(
        f"{root} is not a PushT LeRobot dataset ({why}); generate one with: {GENERATE_HINT}"
    )


def load_demos(root: str | os.PathLike) -> dict:
    """Read a dataset written by ``write_demos`` back through LeRobotDataset, offline.

    Returns, in frame order, one array per feature: ``state`` (N, 2) and
    ``environment_state`` (N, 8) float32 (side by side, the env's observation: OBS_NAMES),
    ``action`` (N, 2) float32, ``next_reward`` (N,) float32, ``next_done`` and
    ``next_success`` (N,) bool, and ``episode_index`` (N,) int64. Raises ValueError (naming
    the command that writes a dataset) if ``root`` is not such a dataset.
    """
    root = Path(root)
    info_path = root / "meta" / "info.json"
    # Check before LeRobotDataset sees the folder: it would create a missing root and
    # fall back to downloading from the hub.
    if not info_path.is_file():
        raise _not_a_dataset(root, "no meta/info.json")
    try:
        info = json.loads(info_path.read_text())
        features = info["features"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise _not_a_dataset(root, f"unreadable meta/info.json: {err}") from None
    for key, spec in FEATURES.items():
        got = features.get(key) if isinstance(features, dict) else None
        if (
            not isinstance(got, dict)
            or got.get("dtype") != spec["dtype"]
            or list(got.get("shape", ())) != list(spec["shape"])
        ):
            want = f"{spec['dtype']} {spec['shape']}"
            raise _not_a_dataset(root, f"feature {key!r} missing or not {want}")
    args = read_demo_args(root) or {}
    repo_id = args.get("repo_id", REPO_ID)
    try:
        with _offline_lerobot() as LeRobotDataset:
            ds = LeRobotDataset(repo_id, root=root, video_backend=VIDEO_BACKEND)
            hf = ds.hf_dataset.with_format("numpy")
            columns = {key: np.asarray(hf[key][:]) for key in (*FEATURES, "episode_index")}
    except Exception as err:  # a half-written or foreign folder: say what to do
        why = f"LeRobotDataset could not read it: {type(err).__name__}: {err}"
        raise _not_a_dataset(root, why) from err
    n = len(columns["episode_index"])
    out = {"episode_index": columns.pop("episode_index").astype(np.int64).reshape(-1)}
    for key, spec in FEATURES.items():
        value = columns[key].astype(spec["dtype"]).reshape(n, -1)
        if value.shape != (n, *spec["shape"]):
            want = (n, *spec["shape"])
            raise _not_a_dataset(root, f"{key!r} has shape {value.shape}, not {want}")
        name = key.removeprefix("observation.").replace(".", "_")
        out[name] = value.reshape(n) if spec["shape"] == (1,) else value
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m reference.pusht.demos",
        description="Write scripted-expert PushT demonstrations as a LeRobotDataset (v3.0).",
    )
    parser.add_argument("--episodes", type=int, required=True, help="episodes to record (>= 1)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses env seed SEED + i")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder (must not exist)")
    ns = parser.parse_args(argv)
    if ns.episodes < 1:
        parser.error("--episodes must be >= 1")
    if ns.out.exists():
        parser.error(f"{ns.out} already exists; delete it or choose another --out")

    def show(done: int, total: int) -> None:
        print(f"\rrecording episode {done}/{total}", end="", file=sys.stderr, flush=True)

    start = time.perf_counter()
    try:
        path = write_demos(ns.out, ns.episodes, ns.seed, progress=show)
    except ValueError as err:  # e.g. lerobot missing: one line saying what to do
        print(f"\nerror: {err}", file=sys.stderr)
        return 2
    print(file=sys.stderr)
    args = read_demo_args(path) or {}
    rate = args.get("expert_successes", math.nan) / ns.episodes
    print(
        f"wrote {ns.episodes} episodes, {args.get('frames')} frames to {path}; "
        f"expert success {args.get('expert_successes')}/{ns.episodes} ({rate:.0%}); "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
