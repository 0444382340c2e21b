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
GENERATE_HINT = "python -m reference.pusht.demos --episodes N --seed S --out DIR"
STATE_NAMES = [
    "pusher_x", "pusher_y", "tee_x", "tee_y", "tee_sin", "tee_cos",
    "target_x", "target_y", "target_sin", "target_cos",
]  # fmt: skip
ACTION_NAMES = ["pusher_vx", "pusher_vy"]
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (10,), "names": STATE_NAMES},
    "action": {"dtype": "float32", "shape": (2,), "names": ACTION_NAMES},
}


def rollout_expert(seed: int, noise: float = 0.0) -> dict:
    """One expert episode on ``PushTEnv().reset(seed)``.

    Returns ``obs`` (n, 10) float32 (the observation each action was chosen from),
    ``action`` (n, 2) float32, ``success`` bool, ``length`` n and ``return`` (sum of
    rewards). Action noise, if any, comes from its own generator seeded by ``seed``.
    """
    env = PushTEnv()
    obs = env.reset(seed)
    rng = np.random.Generator(np.random.PCG64([seed, 1])) if noise > 0.0 else None
    all_obs, all_act = [], []
    total, info, done = 0.0, {"success": False}, False
    while not done:
        action = expert_action(obs, rng, noise)
        all_obs.append(obs)
        all_act.append(action)
        obs, reward, done, info = env.step(action)
        total += reward
    return {
        "obs": np.stack(all_obs).astype(np.float32),
        "action": np.stack(all_act).astype(np.float32),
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
    from lerobot.datasets import lerobot_dataset

    saved = datasets.config.HF_DATASETS_CACHE, lerobot_dataset.embed_images
    bars_were_on = not datasets.utils.are_progress_bars_disabled()
    with tempfile.TemporaryDirectory(prefix="z2r-hf-datasets-") as cache:
        datasets.config.HF_DATASETS_CACHE = Path(cache)
        datasets.utils.disable_progress_bars()  # one "Map" bar per saved episode otherwise
        lerobot_dataset.embed_images = _embed_images_if_any(saved[1])
        try:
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
            for i in range(episodes):
                ep = rollout_expert(seed + i)
                for obs, act in zip(ep["obs"], ep["action"], strict=True):
                    ds.add_frame({"observation.state": obs, "action": act, "task": TASK})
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

    Returns ``obs`` (N, 10) float32, ``action`` (N, 2) float32 and ``episode_index`` (N,)
    int64, in frame order. Raises ValueError (naming the command that writes a dataset)
    if ``root`` is not such a dataset.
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
            obs = np.array(hf["observation.state"][:], dtype=np.float32)
            action = np.array(hf["action"][:], dtype=np.float32)
            episode_index = np.array(hf["episode_index"][:], dtype=np.int64)
    except Exception as err:  # a half-written or foreign folder: say what to do
        why = f"LeRobotDataset could not read it: {type(err).__name__}: {err}"
        raise _not_a_dataset(root, why) from err
    if obs.ndim != 2 or obs.shape[1:] != (10,) or action.shape != (len(obs), 2):
        raise _not_a_dataset(root, f"unexpected shapes {obs.shape} and {action.shape}")
    return {"obs": obs, "action": action, "episode_index": episode_index.reshape(-1)}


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
    path = write_demos(ns.out, ns.episodes, ns.seed, progress=show)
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
