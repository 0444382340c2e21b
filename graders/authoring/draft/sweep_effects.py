"""The measurements of `draft predict` (sweep.py): the base configuration and each knob at
seeds 0-4, through graders.predict.runs and its store of reference runs, and the decision
whether a knob's effect on a metric qualifies (`Effect`; the rules are in sweep.py's
docstring)."""

from __future__ import annotations

import dataclasses
import math
import statistics

from graders.authoring.draft.knobs import BASE_ARGV, BASE_CONFIG, METRICS, Knob, Metric
from graders.predict.runs import stored_runs

SEEDS = (0, 1, 2, 3, 4)
NOISE_SIGMAS = 3.0   # the noise band, in sigma_pair
MARGIN = 1.5         # the smallest change must be this many noise bands
SURENESS = 2.0       # the mean change must clear the threshold by this many sd across seeds
BASE = "base"        # the run name of the exercise configuration


# ---- measuring -------------------------------------------------------------------------------
def run_spec(knob: Knob | None, seed: int) -> dict:
    """The run spec of the base configuration, or of `knob` turned, at `seed`."""
    argv = list(BASE_ARGV)
    argv[argv.index("--seed") + 1] = str(seed)
    config = {**BASE_CONFIG, "seed": seed}
    if knob is not None:
        flag, value = knob.flags
        if flag in argv:  # a base flag: change its value, so the command reads as one setting
            argv[argv.index(flag) + 1] = value
        else:
            argv += [flag, value]
        config |= knob.config
    return {"argv": argv, "config": config}


def measure(knobs: list[Knob], parallel: int | None = None) -> dict[str, list[dict]]:
    """{run name: [metrics at each seed of SEEDS]} for the base and every knob, from the store
    of reference runs (graders.predict.runs.stored_runs: a run of the same configuration and
    reference code is reused; the rest run now). RunProblem if one fails."""
    named = [(BASE, None), *((k.name, k) for k in knobs)]
    found = stored_runs({f"{name}-seed{seed}": run_spec(knob, seed)
                         for name, knob in named for seed in SEEDS}, parallel)
    return {name: [found[f"{name}-seed{seed}"].metrics for seed in SEEDS] for name, _ in named}


# ---- deciding --------------------------------------------------------------------------------
def _round(x: float, digits: int = 6) -> float:
    return float(f"{x:.{digits}g}")


def _nice(x: float, up: bool) -> float:
    """x to two significant digits, rounded up or down (a threshold a person can read)."""
    if x <= 0:
        return 0.0
    step = 10 ** (math.floor(math.log10(x)) - 1)
    n = math.ceil(x / step - 1e-9) if up else math.floor(x / step + 1e-9)
    return _round(n * step)


@dataclasses.dataclass
class Effect:
    """One knob's effect on one metric at seeds 0-4, and whether it qualifies."""
    knob: Knob
    metric: Metric
    base: list[float]
    changed: list[float]

    @property
    def deltas(self) -> list[float]:
        return [c - b for b, c in zip(self.base, self.changed, strict=True)]

    @property
    def sigma_pair(self) -> float:
        """The spread of the change between two runs that differ by seed noise alone: sqrt(2)
        times the metric's seed-to-seed standard deviation at the exercise configuration."""
        return math.sqrt(2) * statistics.stdev(self.base)

    @property
    def band(self) -> float:
        """No real change: a knob without effect moves the metric by less than this (3
        sigma_pair, exceeded 0.3 % of the time under a normal model), or by less than the
        metric's floor when that is larger."""
        return max(self.metric.floor, NOISE_SIGMAS * self.sigma_pair)

    @property
    def smallest(self) -> float:
        return min(abs(d) for d in self.deltas)

    @property
    def sign(self) -> int:
        """+1 or -1 when every seed moves the same way, else 0."""
        if all(d > 0 for d in self.deltas):
            return 1
        if all(d < 0 for d in self.deltas):
            return -1
        return 0

    @property
    def margin(self) -> float:
        """The smallest change in noise bands (qualifies at MARGIN)."""
        return self.smallest / self.band

    @property
    def sureness(self) -> float:
        """How far the mean change lies beyond the threshold, in standard deviations of the
        change across seeds: an unmeasured seed lands beyond the threshold too when this is
        large (qualifies at SURENESS)."""
        spread = statistics.stdev(self.deltas)
        beyond = abs(statistics.fmean(self.deltas)) - self.threshold
        return beyond / spread if spread > 0 else math.inf

    @property
    def qualifies(self) -> bool:
        return self.sign != 0 and self.margin >= MARGIN and self.sureness >= SURENESS

    def why_not(self) -> str:
        if all(d == 0 for d in self.deltas):
            return "no change at any seed"
        if self.sign == 0:
            return "the direction differs between seeds"
        if self.margin < MARGIN:
            return (f"too small: the smallest change {self.smallest:.3g} is {self.margin:.2f} "
                    f"noise bands of {self.band:.3g} (needs {MARGIN:g})")
        return (f"too unsteady: the mean change clears the threshold {self.threshold:g} by "
                f"{self.sureness:.2f} standard deviations across seeds (needs {SURENESS:g})")

    @property
    def no_change_limit(self) -> float:
        """'No real change': a change smaller than this (the band, rounded up)."""
        return _nice(self.band, up=True)

    @property
    def threshold(self) -> float:
        """The effect: a change of at least this, about halfway between the band and the
        smallest measured change (a short number, kept above the no-change limit)."""
        mid = (self.band + self.smallest) / 2
        for digits in (1, 2, 3, 4):
            value = float(f"{mid:.{digits}g}")
            if self.no_change_limit < value <= self.smallest:
                return value
        return _round(mid)

    @property
    def verb(self) -> str:
        return self.metric.falls if self.sign < 0 else self.metric.rises

    def summary(self) -> str:
        lo, hi = sorted((min(map(abs, self.deltas)), max(map(abs, self.deltas))))
        return (f"{self.metric.name} {self.verb} at every one of seeds {SEEDS[0]}-{SEEDS[-1]} "
                f"(by {lo:.3g} to {hi:.3g}); the smallest change is {self.margin:.1f} times the "
                f"noise band of {self.band:.3g}")

    def measurements(self) -> dict:
        return {"metric": self.metric.key, "seeds": list(SEEDS),
                "base": [_round(v) for v in self.base],
                "changed": [_round(v) for v in self.changed],
                "change": [_round(d) for d in self.deltas],
                "sigma_pair": _round(self.sigma_pair), "noise_band": _round(self.band),
                "margin": _round(self.margin), "sureness": _round(self.sureness),
                "threshold": self.threshold,
                "no_change_limit": self.no_change_limit, "direction": self.verb,
                "summary": self.summary()}


def effects(knob: Knob, runs: dict[str, list[dict]]) -> list[Effect]:
    return [Effect(knob, METRICS[key], [m[key] for m in runs[BASE]],
                   [m[key] for m in runs[knob.name]]) for key in knob.asks]
