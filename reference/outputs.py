"""Optional rerun recording for `diffusion.py --rerun` (needs the `rerun` extra: rerun-sdk).

Kept out of diffusion.py: it is plumbing, and rerun-sdk is an optional ~500 MB install."""

from __future__ import annotations

from pathlib import Path

import rerun as rr
import torch


class Recorder:
    """Writes one .rrd file: forward noising, the reverse cloud per step, losses, a rollout."""

    def __init__(self, path: Path):
        rr.init("ch1.4-diffusion", spawn=False)
        rr.save(str(path))

    def toy(self, ring: torch.Tensor, sched, losses: list[float], trace: list[torch.Tensor]):
        gen = torch.Generator().manual_seed(0)
        noise = torch.randn(ring.shape, generator=gen)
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
            rr.set_time("iteration", sequence=i)
            rr.log(entity, rr.Scalars(value))

    def rollout(self, episode: int, step: int, env) -> None:
        if episode == 0:  # the first evaluation episode of the trained policy
            pose = env.poses()
            rr.set_time("control_step", sequence=step)
            rr.log("pusht/block", rr.Points2D([pose["block"][:2]], radii=0.02))
            rr.log("pusht/pusher", rr.Points2D([pose["pusher"]], radii=0.015))
