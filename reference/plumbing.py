"""Everything `diffusion.py` needs that is not the method: its command line, progress bars,
a small Adam, metrics.json (atomic, rounded, with provenance), the run's record (loss
histories and SVG pictures beside metrics.json) and the optional rerun recording (`--rerun`,
needs the `rerun` extra). Kept out of the teaching file."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import sys
import weakref
from pathlib import Path

import numpy as np
import torch

from reference.atomic import write_text_atomic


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


# --- progress of the long phases ---
_BARS: weakref.WeakSet = weakref.WeakSet()  # bars not yet closed (see close_progress)
_CALLBACK_BARS: dict[str, object] = {}      # progress()'s bars, one per label


def progress_bar(iterable, label: str, unit: str = "it", total: int | None = None):
    """`iterable` inside a tqdm bar (count, rate, ETA) on stderr when stderr is a terminal.
    Anywhere else (a log file, a test, the graders' captured runs) it prints nothing: those
    readers want the results on stdout, not a stream of redrawn lines. A loop that breaks
    early closes its bar where it stopped."""
    from tqdm import tqdm  # ~70 ms: only full runs have long phases, --toy-only never pays
    bar = tqdm(iterable, desc=label, unit=unit, total=total, file=sys.stderr,
               disable=not _is_terminal(sys.stderr), **_screen(sys.stderr))
    _BARS.add(bar)
    return bar


def progress(label: str, done: int, total: int) -> None:
    """The same bar for code that reports `done` of `total` itself (the demo writer calls
    back once per episode): a bar opens at the first report and closes at the last."""
    bar = _CALLBACK_BARS.get(label)
    if bar is None or done <= bar.n:  # a new phase under the same label starts afresh
        if bar is not None:
            bar.close()
        bar = _CALLBACK_BARS[label] = progress_bar(None, label, total=total)
    bar.update(done - bar.n)
    if done >= total:
        bar.close()
        del _CALLBACK_BARS[label]


def close_progress() -> None:
    """Close every open bar, so that a message after an interrupt starts on its own line."""
    _CALLBACK_BARS.clear()
    for bar in list(_BARS):
        bar.close()


def _is_terminal(stream) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def _screen(stream) -> dict:
    """The bar follows the terminal's width when the terminal knows its size. One of unknown
    size (the pty that `script` or a CI runner opens) says 0 x 0, and tqdm draws nothing on
    a screen 0 rows high: then assume 100 x 24."""
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):  # no file descriptor behind the stream
        size = os.terminal_size((0, 0))
    if size.columns > 0 and size.lines > 0:
        return {"dynamic_ncols": True}
    return {"ncols": 100, "nrows": 24}


# --- the optimiser ---
class Adam:
    """Adam (Kingma & Ba): the update of torch.optim.Adam, driven the same way (`zero_grad()`,
    `loss.backward()`, `step()`). Written out because torch.optim's first step imports
    torch._dynamo: a second of start-up for a toy that trains in two. The parameters become
    views into one flat vector, so a step is a few tensor operations however many weight
    tensors the model has: for models this small, the number of operations, not their size,
    sets the time."""

    def __init__(self, params, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params, self.lr, self.betas, self.eps, self.t = list(params), lr, betas, eps, 0
        self.flat = torch.cat([p.detach().flatten() for p in self.params])
        start = 0
        for p in self.params:  # from here on, p is a window onto self.flat
            p.data = self.flat[start:start + p.numel()].view_as(p)
            start += p.numel()
        self.m = torch.zeros_like(self.flat)  # running mean of the gradient
        self.v = torch.zeros_like(self.flat)  # ... and of its square

    def zero_grad(self) -> None:
        """Forget the last step's gradients: `backward()` adds into `.grad`, it never resets it."""
        for p in self.params:
            p.grad = None  # as torch.optim's default: no tensor to zero, backward() makes one

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step from the gradients the last `backward()` left in each `.grad`."""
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
    """Sorted keys, six significant digits, written atomically (reference/atomic.py): an
    interrupted run leaves the old file or none."""
    write_text_atomic(path, json.dumps(rounded(data), indent=2, sort_keys=True) + "\n")


def provenance(program: Path, wall_time: float) -> dict:
    """Which code, on which libraries, took how long: kept apart from the measured results."""
    source = hashlib.sha256(program.read_bytes()).hexdigest()
    return {"code_sha256": source, "wall_time_s": round(wall_time, 2), "numpy": np.__version__,
            "python": platform.python_version(), "torch": torch.__version__}


# --- what a run leaves besides its numbers ---
class RunRecord:
    """What a run did, beside metrics.json (which stays the numbers alone): every loss
    history in losses.json, and as pictures losses.svg (the curves) and ring.svg (the toy's
    samples). With --rerun, also a .rrd recording: the same losses, the forward and reverse
    clouds step by step and a rollout (needs the optional rerun-sdk)."""

    def __init__(self, out: Path, rerun: bool = False):
        self.out = out
        self.histories: dict[str, dict] = {}
        self.clouds: dict[str, list[list[float]]] = {}
        self.rerun = open_recorder(out / "diffusion.rrd") if rerun else None

    def ring(self, clouds: dict[str, torch.Tensor], sched, trace: list[torch.Tensor]) -> None:
        """The toy's point clouds by name (`target`: the training ring; `diffusion`,
        `regression`: each model's samples) and the reverse process step by step."""
        self.clouds = {name: points.tolist() for name, points in clouds.items()}
        if self.rerun:
            self.rerun.toy(clouds["target"], sched, trace)

    def losses(self, histories: dict[str, list[float]], per: str) -> None:
        """Loss histories by name, one value per `per` ("iteration", "epoch") each."""
        for name, values in histories.items():
            self.histories[name] = {"per": per, "values": [float(v) for v in values]}
            if self.rerun:
                self.rerun.losses(f"{name}/loss", values)

    def rollout(self, episode: int, step: int, env) -> None:
        if self.rerun:
            self.rerun.rollout(episode, step, env)

    def write(self) -> list[Path]:
        """Write what was recorded, each file atomically; returns the paths written."""
        # site_render's drawing code is plain Python over lists and never imports torch, so
        # importing it here (lazily: only when a run writes its pictures) lets the run and the
        # chapter page draw the ring the same way without the page depending on the reference.
        from site_render.panels import loss_curves_svg, ring_svg
        written = []
        if self.histories:
            write_json_atomic(self.out / "losses.json", self.histories)
            curves = [(f"{name} loss", h["per"], h["values"]) for name, h in self.histories.items()]
            written += [self.out / "losses.json", self._svg("losses.svg", loss_curves_svg(curves))]
        if self.clouds:
            written.append(self._svg("ring.svg", ring_svg(self.clouds)))
        return written

    def _svg(self, name: str, text: str) -> Path:
        write_text_atomic(self.out / name, text)
        return self.out / name


INSTALL = (".venv/bin/pip install --require-hashes --no-deps -r requirements-rerun.lock   "
           "(or: pip install -e '.[rerun]')")


def open_recorder(path: Path) -> RerunRecording | None:
    """A recording to `path`, or None (with a hint on stderr) when rerun-sdk is missing."""
    try:
        import rerun  # optional and large: imported only for --rerun
    except ImportError:
        print(f"--rerun: rerun-sdk is not installed; install it with  {INSTALL}\n"
              "Continuing without a recording.", file=sys.stderr)
        return None
    return RerunRecording(rerun, path)


class RerunRecording:
    """Writes one .rrd file: forward noising, the reverse cloud per step, losses, a rollout."""

    def __init__(self, rr, path: Path):
        self.rr = rr
        rr.init("ch1-4-diffusion", spawn=False)
        rr.save(str(path))

    def toy(self, ring: torch.Tensor, sched, trace: list[torch.Tensor]) -> None:
        rr = self.rr
        noise = torch.randn(ring.shape, generator=torch.Generator().manual_seed(0))
        for t in range(sched.steps):  # forward: the ring dissolves into N(0, I)
            rr.set_time("noise_step", sequence=t)
            x_t = sched.acp[t].sqrt() * ring + (1 - sched.acp[t]).sqrt() * noise
            rr.log("toy/forward", rr.Points2D(x_t.numpy(), radii=0.01))
        for k, cloud in enumerate(trace):  # reverse: noise condenses onto the ring
            rr.set_time("denoise_step", sequence=k)
            rr.log("toy/reverse", rr.Points2D(cloud.numpy(), radii=0.01))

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
