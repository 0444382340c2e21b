"""Everything `diffusion.py` needs that is not the method: its command line, progress lines,
a small Adam, metrics.json (atomic, rounded, with provenance) and the optional rerun
recording (`--rerun`, needs the `rerun` extra). Kept out of the teaching file."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np
import torch


# --- the command line, built from a dataclass of flags ---
def arg(default, help: str, **kw):
    """A command-line flag: its default, one line of help, and optionally `flag` (its name
    when not `--<field>`) and `choices`."""
    return dataclasses.field(default=default, metadata={"help": help, **kw})


def flag_of(field: dataclasses.Field) -> str:
    return field.metadata.get("flag", f"--{field.name}")


def cli_parser(fields_of, description: str) -> argparse.ArgumentParser:
    """An argparse parser with one flag per field of the dataclass `fields_of` (see `arg`):
    bool fields are switches, the others take a value of the field's type."""
    parser = argparse.ArgumentParser(description=description)
    for f in dataclasses.fields(fields_of):
        if f.type == "bool":
            parser.add_argument(flag_of(f), dest=f.name, action="store_true",
                                help=f.metadata["help"])
            continue
        kind = {"int": int, "float": float, "str": str}[f.type]
        parser.add_argument(flag_of(f), dest=f.name, type=kind, default=f.default,
                            help=f.metadata["help"], choices=f.metadata.get("choices"))
    return parser


def progress(label: str, done: int, total: int) -> None:
    """Long phases report every quarter, on stderr (stdout keeps the results)."""
    if done == total or done % max(1, total // 4) == 0:
        print(f"  {label}: {done}/{total}", file=sys.stderr, flush=True)


# --- the optimiser ---
class Adam:
    """Adam (Kingma & Ba), the same update as torch.optim.Adam. Written out because
    torch.optim's first step imports torch._dynamo: a second of start-up for a toy that
    trains in two. The parameters become views into one flat vector, so a step is a few
    tensor operations however many weight tensors the model has: for models this small,
    the number of operations, not their size, sets the time."""

    def __init__(self, params, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params, self.lr, self.betas, self.eps, self.t = list(params), lr, betas, eps, 0
        self.flat = torch.cat([p.detach().flatten() for p in self.params])
        start = 0
        for p in self.params:  # from here on, p is a window onto self.flat
            p.data = self.flat[start:start + p.numel()].view_as(p)
            start += p.numel()
        self.m = torch.zeros_like(self.flat)  # running mean of the gradient
        self.v = torch.zeros_like(self.flat)  # ... and of its square

    @torch.no_grad()
    def step(self, loss: torch.Tensor) -> None:
        """Backpropagate `loss` from fresh gradients, then take one Adam step."""
        for p in self.params:
            p.grad = None
        loss.backward()
        grad = torch.cat([p.grad.flatten() for p in self.params])
        self.t += 1
        (b1, b2), fix1, fix2 = self.betas, 1 - self.betas[0] ** self.t, 1 - self.betas[1] ** self.t
        self.m.lerp_(grad, 1 - b1)
        self.v.mul_(b2).addcmul_(grad, grad, value=1 - b2)
        self.flat.addcdiv_(self.m, (self.v / fix2).sqrt_().add_(self.eps), value=-self.lr / fix1)


# --- what a run writes ---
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
