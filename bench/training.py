"""Benchmark of the reference's training loops: the hand-written Adam in its real setting.

Times `train_toy` (2000 Adam steps on the ring denoiser) and `train_policy` (a few epochs on
synthetic demonstrations of the default size), in this process, one thread, as `main()` runs
them. Both functions keep their signatures whatever the loop inside looks like, so the same
benchmark measures a change to the training step before and after it.

Not a test (no timing assertion): `python -m bench --only training` or
`python -m bench.training [--repeats N]`.
"""

from __future__ import annotations

import argparse
import statistics
import time

POLICY_EPOCHS = 20
DEMO_FRAMES = 12_000  # about what the default 100 demonstrations give


def _time(fn, repeats: int) -> list[float]:
    fn()  # warm-up: first-call allocations and lazy imports are not the loop
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def bench(repeats: int = 5) -> dict[str, float]:
    import torch

    from reference import diffusion as d
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        args = d.parse_args(["--epochs", str(POLICY_EPOCHS)])
        gen = torch.Generator().manual_seed(0)
        demos = {"obs": torch.rand(DEMO_FRAMES, 10, generator=gen),
                 "act": torch.randn(DEMO_FRAMES, 2, generator=gen)}
        sched = d.make_schedule(args.denoising_steps)
        rows = {"train_toy (2000 Adam steps)": _time(lambda: d.train_toy(args), repeats),
                f"train_policy ({POLICY_EPOCHS} epochs)":
                    _time(lambda: d.train_policy(args, demos, sched), repeats)}
    finally:
        torch.set_num_threads(threads)
    medians = {}
    for name, times in rows.items():
        medians[name] = statistics.median(times)
        steps = d.TOY_ITERS if name.startswith("train_toy") else \
            POLICY_EPOCHS * -(-DEMO_FRAMES // args.batch_size)
        print(f"{name:<34} median {medians[name]:7.3f} s  (n={len(times)}, "
              f"min {min(times):.3f}; {medians[name] / steps * 1e6:.0f} us per step)", flush=True)
    return medians


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    bench(parser.parse_args().repeats)
