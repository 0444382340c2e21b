"""What `diffusion.py` writes: metrics.json (atomic, rounded, with provenance) and the optional
rerun recording (`--rerun`, needs the `rerun` extra). Plumbing, kept out of the teaching file."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np
import torch


def rounded(value):
    """Six significant digits: stable across runs, small enough to read."""
    if isinstance(value, float):
        return float(f"{value:.6g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    return [rounded(v) for v in value] if isinstance(value, list) else value


def write_json_atomic(path: Path, data: dict) -> None:
    """Write to a temporary sibling, then rename: an interrupted run leaves the old file or none."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(rounded(data), indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def provenance(program: Path, wall_time: float) -> dict:
    """Which code, on which libraries, took how long: kept apart from the measured results."""
    source = hashlib.sha256(program.read_bytes()).hexdigest()
    return {"code_sha256": source, "wall_time_s": round(wall_time, 2), "numpy": np.__version__,
            "python": platform.python_version(), "torch": torch.__version__}


INSTALL = ".venv/bin/pip install 'rerun-sdk==0.41.0'   (or: pip install -e '.[rerun]')"


def open_recorder(path: Path) -> Recorder | None:
    """A Recorder writing `path`, or None (with a hint on stderr) when rerun-sdk is missing."""
    try:
        import rerun  # optional and large: imported only for --rerun
    except ImportError:
        print(f"--rerun: rerun-sdk is not installed; install it with  {INSTALL}\n"
              "Continuing without a recording.", file=sys.stderr)
        return None
    return Recorder(rerun, path)


class Recorder:
    """Writes one .rrd file: forward noising, the reverse cloud per step, losses, a rollout."""

    def __init__(self, rr, path: Path):
        self.rr = rr
        rr.init("ch1-4-diffusion", spawn=False)
        rr.save(str(path))

    def toy(self, ring: torch.Tensor, sched, losses: list[float], trace: list[torch.Tensor]):
        rr = self.rr
        noise = torch.randn(ring.shape, generator=torch.Generator().manual_seed(0))
        for t in range(sched.steps):  # forward: the ring dissolves into N(0, I)
            rr.set_time("noise_step", sequence=t)
            x_t = sched.acp[t].sqrt() * ring + (1 - sched.acp[t]).sqrt() * noise
            rr.log("toy/forward", rr.Points2D(x_t.numpy(), radii=0.01))
        for k, cloud in enumerate(trace):  # reverse: noise condenses onto the ring
            rr.set_time("denoise_step", sequence=k)
            rr.log("toy/reverse", rr.Points2D(cloud.numpy(), radii=0.01))
        self.losses("toy/loss", losses)

    def losses(self, entity: str, losses: list[float]) -> None:
        for i, value in enumerate(losses):
            self.rr.set_time("iteration", sequence=i)
            self.rr.log(entity, self.rr.Scalars(value))

    def rollout(self, episode: int, step: int, env) -> None:
        if episode == 0:  # the first evaluation episode of the trained policy
            pose, rr = env.poses(), self.rr
            rr.set_time("control_step", sequence=step)
            rr.log("pusht/block", rr.Points2D([pose["block"][:2]], radii=0.02))
            rr.log("pusht/pusher", rr.Points2D([pose["pusher"]], radii=0.015))
