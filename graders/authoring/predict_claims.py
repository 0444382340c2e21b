"""The authoring check of a predict-then-run exercise, as a library (the promotion gate uses it).

An exercise is sound when its answer key names exactly one choice, no measurement can make two
choices hold at once, and on the reference program, at several seeds, exactly one choice holds
and it is the intended one. The reference runs are real `reference/diffusion.py --toy-only`
processes launched through `graders.predict.runs` (the path a learner's check takes), with only
the seed changed, at most one process per core at a time, and kept in its store of runs.
"""

from __future__ import annotations

import dataclasses

from hypothesis import HealthCheck, Verbosity, given, settings
from hypothesis import strategies as st

from graders.predict.exercise import PredictExercise, measured_outcome
from graders.predict.keys import is_intended, unseal
from graders.predict.runs import REQUIRED_METRICS, RunProblem, stored_runs

DISJOINT_EXAMPLES = 400


def intended_choices(ex: PredictExercise) -> list[str]:
    """Every choice the salted answer hash matches (a sound exercise has exactly one)."""
    return [c for c in ex.choices if is_intended(ex.meta, c)]


def explanation(ex: PredictExercise, choice: str) -> str | None:
    """The sealed explanation, opened with `choice` (None when it is not the sealing letter)."""
    return unseal(ex.meta["explanation_sealed"], ex.id, ex.meta["answer_salt"], choice)


def _metric_strategy(key: str) -> st.SearchStrategy:
    # Bounded ranges: what the reference can report, a little beyond (a radius above 1 etc.).
    if key.endswith("_modes_covered"):
        return st.integers(0, 8)
    if key.endswith("_ring_hit"):
        return st.floats(0, 1)
    if key.endswith("_mean_radius"):
        return st.floats(0, 3)
    return st.floats(0, 2)


def metrics_strategy(ex: PredictExercise) -> st.SearchStrategy:
    """Synthetic measurements {run: {metric: value}} shaped like the exercise's runs."""
    one = st.fixed_dictionaries({k: _metric_strategy(k) for k in REQUIRED_METRICS})
    return st.fixed_dictionaries({name: one for name in ex.runs})


def overlapping_choices(ex: PredictExercise, examples: int = DISJOINT_EXAMPLES
                        ) -> tuple[dict, list[str]] | None:
    """A measurement on which two or more choices hold (shrunk by Hypothesis), or None when a
    derandomized search of `examples` measurements finds none. A predicate that raises on a
    well-formed measurement counts as a finding too (its message is returned as the choice)."""
    found: list[tuple[dict, list[str]]] = []

    @settings(max_examples=examples, derandomize=True, database=None, deadline=None,
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False,
              verbosity=Verbosity.quiet)
    @given(metrics=metrics_strategy(ex))
    def search(metrics: dict) -> None:
        try:
            holding = measured_outcome(ex, metrics)[1]
        except (KeyError, TypeError, ValueError, ArithmeticError) as err:
            holding = [f"a predicate raised {type(err).__name__}: {err}", "?"]
        if len(holding) > 1:
            found.append((metrics, holding))
            raise AssertionError("overlap")

    try:
        search()
    except AssertionError:
        return found[-1]  # the last failing call is the shrunk one
    return None


@dataclasses.dataclass
class SeedOutcome:
    """What the reference measured at one seed, and which choices held."""
    seed: int
    metrics: dict          # {run name: metrics.json}
    holding: list[str]
    outcome: str | None    # the one choice that held, or None

    def numbers(self, ex: PredictExercise) -> dict[str, float]:
        return {f"{run}.{key}": self.metrics[run][key] for _, run, key in ex.numbers}


def base_seed(ex: PredictExercise) -> int:
    """The seed the exercise's runs are configured with (the learner's run)."""
    seeds = {spec["config"].get("seed", 0) for spec in ex.runs.values()}
    if len(seeds) != 1:
        raise ValueError(f"{ex.id}: RUNS use different seeds {sorted(seeds)}")
    return int(seeds.pop())


def seeded_spec(spec: dict, seed: int) -> dict:
    """The run spec with its seed replaced, in the argv and in the expected config."""
    argv = list(spec["argv"])
    if "--seed" in argv:
        argv[argv.index("--seed") + 1] = str(seed)
    else:
        argv += ["--seed", str(seed)]
    return {**spec, "argv": argv, "config": {**spec["config"], "seed": seed}}


def outcome_of(ex: PredictExercise, seed: int, metrics: dict) -> SeedOutcome:
    outcome, holding = measured_outcome(ex, metrics)
    return SeedOutcome(seed, metrics, holding, outcome)


def reference_outcomes(ex: PredictExercise, seeds: list[int],
                       parallel: int | None = None) -> list[SeedOutcome]:
    """The reference run for every run of the exercise at each seed (from the store of
    `stored_runs`, or run now), read back through `read_run`, and the predicates evaluated.
    RunProblem on a failed run."""
    specs = {(seed, name): seeded_spec(spec, seed) for seed in seeds
             for name, spec in ex.runs.items()}
    found = stored_runs({f"seed{s}-{n}": spec for (s, n), spec in specs.items()}, parallel)
    return [outcome_of(ex, seed, {name: found[f"seed{seed}-{name}"].metrics
                                  for name in ex.runs}) for seed in seeds]


def false_claims(ex: PredictExercise, choice: str, metrics: dict) -> list[str]:
    """The docstrings of the numbers `choice`'s text states (CLAIMS) that the metrics
    contradict: a right letter must also give the measured reason."""
    return [(f.__doc__ or f.__name__).strip() for f in ex.claims.get(choice, [])
            if not f(metrics)]


__all__ = ["RunProblem", "SeedOutcome", "base_seed", "explanation", "false_claims",
           "intended_choices",
           "metrics_strategy", "outcome_of", "overlapping_choices", "reference_outcomes",
           "seeded_spec"]
