"""LeRobot's own tools on our demos (`make bench`; not collected by pytest):

    python -m bench.lerobot      # lerobot-train (2 steps) and lerobot-dataset-viz

Each command runs as a user types it, from the venv's console scripts, on a fresh 3-episode
dataset, offline. A run that fails, or leaves no checkpoint or no recording of the episode,
stops the benchmark with the command's last lines. `lerobot-dataset-viz` needs the optional
rerun extra (`make bench` installs requirements-rerun.lock)."""

from __future__ import annotations

import importlib.util
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
EPISODES, SEED, VIZ_EPISODE = 3, 0, 1
# lerobot-train with the diffusion policy's defaults (a 248M-weight U-Net) on the CPU.
TRAIN_FLAGS = ["--policy.type=diffusion", "--policy.device=cpu", "--policy.push_to_hub=false",
               "--steps=2", "--batch_size=4", "--num_workers=0", "--eval_freq=0",
               "--save_freq=2", "--log_freq=1", "--wandb.enable=false"]
GOALS = {"lerobot-train": 300.0, "lerobot-dataset-viz": 60.0}  # s, the 2-core machine


class BenchFailure(RuntimeError):
    pass


def _run(name: str, cmd: list[str], cwd: Path, env: dict) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=1800)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
        raise BenchFailure(f"{name} exited {proc.returncode}:\n{tail}")
    return seconds


def _row(name: str, seconds: float, note: str) -> None:
    goal = GOALS[name]
    print(f"{name:<34} {seconds:7.1f} s  goal <= {goal:g} s  "
          f"{'ok' if seconds <= goal else 'OVER':<4} {note}", flush=True)


def bench(repeats: int = 1) -> None:
    """One run of each (they take minutes; `repeats` is ignored)."""
    from reference.pusht.demos import REPO_ID, load_demos, write_demos

    with tempfile.TemporaryDirectory(prefix="z2r-bench-lerobot-") as tmp:
        work = Path(tmp)
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
               "HF_HOME": str(work / "hf-home"), "WANDB_MODE": "disabled"}
        demos = write_demos(work / "demos", EPISODES, SEED)
        dataset = ["--dataset.repo_id=" + REPO_ID, f"--dataset.root={demos}"]

        out = work / "train"
        seconds = _run("lerobot-train", [str(BIN / "lerobot-train"), *dataset, *TRAIN_FLAGS,
                                         f"--output_dir={out}"], work, env)
        weights = out / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors"
        if not weights.is_file():
            raise BenchFailure(f"lerobot-train left no step-2 checkpoint at {weights}")
        _row("lerobot-train", seconds,
             f"2 steps, diffusion defaults, checkpoint {weights.stat().st_size >> 20} MB")

        if importlib.util.find_spec("rerun") is None:
            print("lerobot-dataset-viz: skipped, rerun-sdk is not installed (make bench installs "
                  "it: pip install --require-hashes --no-deps -r requirements-rerun.lock)")
            return
        viz = work / "viz"
        seconds = _run("lerobot-dataset-viz", [
            str(BIN / "lerobot-dataset-viz"), "--repo-id", REPO_ID, "--root", str(demos),
            "--episode-index", str(VIZ_EPISODE), "--save", "1", "--output-dir", str(viz),
            "--num-workers", "0"], work, env)
        rows, entities = _read_recording(viz)
        frames = int((load_demos(demos)["episode_index"] == VIZ_EPISODE).sum())
        if rows != frames or not {"/state/0", "/action/0", "/next.success"} <= entities:
            raise BenchFailure(f"the recording holds {rows} frames (episode has {frames}) and "
                               f"entities {sorted(entities)}")
        _row("lerobot-dataset-viz", seconds, f"episode {VIZ_EPISODE}: {rows} frames in the .rrd")
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"{'peak memory of the tools':<34} {peak_mb:7.0f} MB", flush=True)


def _read_recording(folder: Path) -> tuple[int, set[str]]:
    """(frames, entity paths) of the one .rrd that lerobot-dataset-viz wrote into `folder`."""
    import rerun as rr

    files = sorted(folder.glob("*.rrd"))
    if len(files) != 1:
        raise BenchFailure(f"expected one .rrd in {folder}, found {[f.name for f in files]}")
    recording = rr.dataframe.load_recording(str(files[0]))
    entities = {c.entity_path for c in recording.schema().component_columns()}
    rows = recording.view(index="frame_index", contents="/**").select().read_all().num_rows
    return rows, entities


if __name__ == "__main__":
    try:
        bench()
    except BenchFailure as err:
        sys.exit(f"bench_lerobot: {err}")
