"""Stage 3 of `draft bughunt` (measure.py has the others): the ring-toy runs with each mutant
in place at SEEDS, beside the reference's at the same seed, in WORKERS evaluators: whether
the loss still falls (silent) and the samples come out clearly worse (consequential)."""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from graders.authoring.draft.measure import (
    LOSS_FALL,
    RADIUS_ERROR_RATIO,
    RING_HIT_DROP,
    RUN_LIMIT_S,
    SEEDS,
    WORKERS,
    DraftError,
    Record,
    evaluator_for,
    rank,
    toy_argv,
)


# ---- stage 3: the toy runs -------------------------------------------------------------------
def ring_metrics(samples: Any, loss_first: float, loss_last: float) -> dict:
    from reference.diffusion import ring_stats
    stats = ring_stats(samples)
    radius = samples.norm(dim=1)
    finite = radius[radius.isfinite()]
    error = float((finite - 1).abs().mean()) if len(finite) else math.inf
    return {"ring_hit": round(stats["ring_hit"], 4), "modes_covered": stats["modes_covered"],
            "mean_radius": round(stats["mean_radius"], 4) if math.isfinite(
                stats["mean_radius"]) else None,
            "radius_error": round(error, 4) if math.isfinite(error) else None,
            "loss_first": round(loss_first, 4), "loss_last": round(loss_last, 4)}


def loss_falls(m: dict) -> bool:
    return math.isfinite(m["loss_first"]) and math.isfinite(m["loss_last"]) \
        and m["loss_last"] <= LOSS_FALL * m["loss_first"]


def consequential(reference: dict, mutant: dict) -> bool:
    """Clearly worse than the reference at one seed: ring_hit at least RING_HIT_DROP lower,
    or fewer of the 8 sectors covered, or the radial error (mean |r - 1|) RADIUS_ERROR_RATIO
    times the reference's. Measured at the exercise configuration, the reference's ring_hit
    spans 0.95-0.98 over seeds 0-2 and its radial error 0.06-0.08, so each margin is several
    times the spread between seeds."""
    if mutant["radius_error"] is None:
        return True
    return (reference["ring_hit"] - mutant["ring_hit"] >= RING_HIT_DROP
            or mutant["modes_covered"] < reference["modes_covered"]
            or mutant["radius_error"] >= RADIUS_ERROR_RATIO * reference["radius_error"])


def toy_stage(records: list[Record], say: Callable[[str], None], needed: int | None = None,
              workers: int = WORKERS) -> dict[int, dict]:
    """Seed 0 for every live mutant; then the other seeds, best first by seed 0's ranking,
    until `needed` candidates hold at every seed (None: all of them)."""
    toys = _ToyRuns(workers)
    toys.run([(r, SEEDS[0]) for r in records if r.candidate])
    say(f"toy stage, seed {SEEDS[0]}: {sum(r.candidate for r in records)} mutants silent and "
        "consequential")
    # The other seeds in the order seed 0 ranks them, until `needed` hold at every seed: the
    # rest are reported as measured at seed 0 only, never drafted.
    waiting = rank([r for r in records if r.candidate])
    for r in waiting:
        r.confirmed = False
    confirmed = 0
    while waiting and (needed is None or confirmed < needed):
        batch_size = len(waiting) if needed is None else max(workers, needed - confirmed)
        batch, waiting = waiting[:batch_size], waiting[batch_size:]
        toys.run([(r, seed) for r in batch for seed in SEEDS[1:]])
        for r in batch:
            r.confirmed = r.candidate
        confirmed += sum(r.candidate for r in batch)
    say(f"toy stage, seeds {', '.join(map(str, SEEDS))}: {confirmed} mutants silent and "
        f"consequential at every seed" + (f"; {len(waiting)} more measured at seed "
                                          f"{SEEDS[0]} only" if waiting else ""))
    return toys.references


class _ToyRuns:
    """The toy runs of the toy stage, in `workers` evaluator children side by side; the
    reference's run at each seed is trained once (`references`: seed -> its ring metrics)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.references: dict[int, dict] = {}

    def run(self, tasks: list[tuple[Record, int]]) -> None:
        lanes = [tasks[i::self.workers] for i in range(self.workers)]
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            list(pool.map(self._lane, [lane for lane in lanes if lane]))

    def _lane(self, tasks: list[tuple[Record, int]]) -> None:
        from graders.evaluator.errors import LearnerProblem, LearnerStopped
        pending = list(tasks)
        while pending:
            files = {r.path.name: r.path for r, _ in pending}
            with evaluator_for(files) as evaluator:
                while pending:
                    record, seed = pending.pop(0)
                    if record.dropped:
                        continue
                    try:
                        self._one(record, seed, evaluator)
                    except LearnerProblem as err:
                        record.dropped = f"not silent: {err}"
                    except LearnerStopped as err:
                        record.dropped = f"not silent: the toy run was stopped ({err.message})"
                        break

    def _one(self, record: Record, seed: int, evaluator: Any) -> None:
        from graders.evaluator.remote import toy_runs_with
        fn = evaluator.load(record.path.name, record.target.graded, record.target.params,
                            display=record.path.name)
        first = seed not in self.references  # the reference's toy at a seed is trained once
        runs = toy_runs_with(evaluator, fn, record.target.toy_target, toy_argv(seed),
                             seconds=RUN_LIMIT_S, with_reference=first)
        if first:
            ref = runs["reference"]
            if "error" in ref:
                raise DraftError(f"the reference's own toy run failed: {ref['error']}")
            self.references[seed] = ring_metrics(ref["samples"], ref["loss_first"],
                                                 ref["loss_last"])
        mine = runs["yours"]
        if "error" in mine:
            record.dropped = f"not silent: the toy run stops ({mine['error'][:80]})"
            return
        reference = self.references[seed]
        metrics = ring_metrics(mine["samples"], mine["loss_first"], mine["loss_last"])
        record.toy[seed] = {"reference": reference, "mutant": metrics}
        if not loss_falls(metrics):
            record.dropped = (f"not silent: the loss does not fall at seed {seed} "
                              f"({metrics['loss_first']:.3g} -> {metrics['loss_last']:.3g})")
        elif not consequential(reference, metrics):
            record.dropped = (f"not consequential at seed {seed} (ring_hit "
                              f"{metrics['ring_hit']:.2f} vs {reference['ring_hit']:.2f}, "
                              f"radial error {metrics['radius_error']} vs "
                              f"{reference['radius_error']})")
