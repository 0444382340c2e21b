"""`python -m graders draft predict [--knob NAME] [--dry-run]`: predict-then-run candidates drafted
from measured knob sweeps.

For each knob of graders/authoring/draft/knobs.py, the reference runs `--toy-only` at the exercise
configuration and with the knob turned, at seeds 0-4 (through graders.predict.runs, the path a
learner's check takes; runs of the same configuration and reference code are reused from its
store, outputs/runs/). A knob qualifies on a metric when

- the change (knob minus base, paired by seed) has the same sign at every seed;
- even the smallest of the five changes is at least 1.5 noise bands. The band is 3 sigma_pair,
  sigma_pair = sqrt(2) x the metric's seed-to-seed standard deviation at the exercise
  configuration: the spread of the difference of two runs that differ by seed noise alone, so
  a knob without effect stays inside the band (a normal model exceeds it 0.3 % of the time).
  When the metric's floor, the smallest change worth calling real, is larger, it is the band;
- the mean change clears the effect threshold by at least 2 standard deviations of the change
  across seeds, so a seed not measured here would most likely land on the same choice.

The choices state two numbers: "no real change" is a change smaller than the band (rounded up);
the effect, or its opposite, is a change of at least a threshold about halfway between the band
and the smallest measured change, so the worst seed clears it and pure noise does not reach it
(a change between the two matches no choice). Each choice carries the mechanism a person wrote
for it (knobs.py); the measured one becomes the salted answer, its explanation is sealed with
the numbers. Before a candidate is written, the authoring check
(graders.authoring.predict_claims) runs on it with the sweep's own runs: exactly one answer,
no measurement on which two choices hold, and the intended choice, alone, at every seed.

A kept knob that reproduces an existing predict-then-run exercise (it changes a configuration
key that exercise changes, the same way, and that exercise's intended choice holds on the
knob's measurements at every seed) is reported as a duplicate, not written; one that turns a key
an exercise turns, but is no duplicate, is said to overlap it. A candidate's record (the knob,
its measurements, their direction: the answer; the overlaps) is written beside it for the
instructor, to exercises/drafts/exN.json, never into the exercise file. Exit codes: 0 at
least one candidate drafted (or, with --dry-run, qualified), 1 none, 2 bad usage or a run that
failed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import random
import statistics
import sys
import tempfile
from pathlib import Path

from graders.authoring.draft.knobs import (
    BASE_ARGV,
    BASE_CONFIG,
    BASE_TEXT,
    KNOBS,
    METRICS,
    Knob,
    Metric,
)
from graders.authoring.draft.record import free_ids, overlap_text, write_record
from graders.authoring.templating import render
from graders.metadata import MetadataError, find_exercises
from graders.predict.keys import answer_digest, seal
from graders.predict.runs import RunProblem, store_dir, stored_runs
from reference.atomic import create_atomic

GENERATOR = "graders.authoring.draft.sweep 1"
TEMPLATES = Path(__file__).resolve().parent / "templates"   # the exercise files it writes
SEEDS = (0, 1, 2, 3, 4)
NOISE_SIGMAS = 3.0   # the noise band, in sigma_pair
MARGIN = 1.5         # the smallest change must be this many noise bands
SURENESS = 2.0       # the mean change must clear the threshold by this many sd across seeds
BASE = "base"        # the run name of the exercise configuration
EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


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


# ---- duplicates ------------------------------------------------------------------------------
def _config_change(configs: list[dict]) -> dict:
    """{key: (base value, changed value)} between two run configs (seed aside)."""
    a, b = configs
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b))
            if k != "seed" and a.get(k) != b.get(k)}


def _same_way(mine: tuple, theirs: tuple) -> bool:
    if mine[0] != theirs[0]:
        return False
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*mine, *theirs)):
        return (mine[1] > mine[0]) == (theirs[1] > theirs[0])
    return mine[1] == theirs[1]


def _predict_changes(root: Path) -> list[tuple]:
    """(exercise, its base run's name, its other run's name, {key: (base, changed)}) of every
    existing predict-then-run exercise that compares the exercise configuration with one
    other configuration (the only ones a knob can be compared with)."""
    from graders.predict.definition import ExerciseDefinitionError
    from graders.predict.exercise import load_exercise
    plain = {k: v for k, v in BASE_CONFIG.items() if k != "seed"}
    found = []
    for exercise in find_exercises(root):
        if exercise.kind != "predict":
            continue
        try:
            ex = load_exercise(exercise)
        except (ExerciseDefinitionError, MetadataError, OSError):
            continue  # an existing file that does not load is promote's business, not ours
        if len(ex.runs) != 2:
            continue
        names = list(ex.runs)
        configs = [{k: v for k, v in ex.runs[n]["config"].items() if k != "seed"} for n in names]
        if plain not in configs:
            continue  # another base configuration: not comparable
        base_name = names[configs.index(plain)]
        other = names[1 - names.index(base_name)]
        found.append((ex, base_name, other, _config_change([ex.runs[base_name]["config"],
                                                            ex.runs[other]["config"]])))
    return found


def duplicate_of(knob: Knob, runs: dict[str, list[dict]], root: Path) -> str | None:
    """The id of an existing predict-then-run exercise this knob reproduces, or None: one that
    turns a configuration key of this knob the same way, and whose intended choice holds on
    this knob's measurements at every seed (its own predicates decide)."""
    from graders.authoring.predict_claims import intended_choices
    from graders.predict.exercise import measured_outcome
    mine = _config_change([BASE_CONFIG, {**BASE_CONFIG, **knob.config}])
    for ex, base_name, other, theirs in _predict_changes(root):
        if not any(k in theirs and _same_way(v, theirs[k]) for k, v in mine.items()):
            continue
        intended = intended_choices(ex)
        if len(intended) != 1:
            continue
        try:
            same = all(measured_outcome(ex, {base_name: b, other: c})[0] == intended[0]
                       for b, c in zip(runs[BASE], runs[knob.name], strict=True))
        except (KeyError, TypeError, ValueError, ArithmeticError):
            same = False
        if same:
            return ex.id
    return None


def _same_key(mine: tuple, theirs: tuple) -> bool:
    """Two changes of one configuration key that ask about the same thing: a number moved
    either way (fewer or more steps), or a mode set to the same value (one `--break` mode is
    not another)."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in (*mine, *theirs)):
        return True
    return mine == theirs


def overlaps_of(knob: Knob, root: Path) -> list[dict]:
    """The existing predict-then-run exercises that turn a configuration key this knob turns
    too ([{"exercise": id, "key": KEY}]): not duplicates (duplicate_of decides that), but a
    learner who did them has seen that key move."""
    mine = _config_change([BASE_CONFIG, {**BASE_CONFIG, **knob.config}])
    return [{"exercise": ex.id, "key": key} for ex, _, _, theirs in _predict_changes(root)
            for key in sorted(set(mine) & set(theirs)) if _same_key(mine[key], theirs[key])]


# ---- writing ---------------------------------------------------------------------------------
def _literal(value: object, indent: int = 0, width: int = 96, lead: int = 0) -> str:
    """Python source for a plain literal whose block sits at `indent`, its first line starting
    `lead` characters further in: short values on one line, long strings in parenthesised
    pieces (at spaces, or every 76 characters for a blob without any)."""
    pad, inner = " " * indent, " " * (indent + 4)
    flat = _flat(value)
    if flat is not None and len(flat) + indent + lead + 1 <= width:
        return flat
    if isinstance(value, dict):
        items = []
        for k, v in value.items():
            head = f"{inner}{json.dumps(k)}: "
            items.append(f"{head}{_literal(v, indent + 4, width, len(head) - len(inner))},")
        return "{\n" + "\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list | tuple):
        if all(_flat(v) is not None and not isinstance(v, dict | list) for v in value):
            lines, line = [], ""
            for v in value:
                piece = _flat(v) + ", "
                if line and len(inner) + len(line) + len(piece) > width:
                    lines.append(line.rstrip())
                    line = ""
                line += piece
            lines.append(line.rstrip())
            return "[\n" + "\n".join(inner + x for x in lines) + f"\n{pad}]"
        return "[\n" + "\n".join(f"{inner}{_literal(v, indent + 4, width)}," for v in value) \
            + f"\n{pad}]"
    if isinstance(value, str):
        room = max(20, width - len(inner) - 3)
        if " " in value:
            pieces, line = [], ""
            for word in value.split(" "):
                if line and len(json.dumps(line + word, ensure_ascii=False)) > room:
                    pieces.append(line)
                    line = ""
                line += word + " "
            pieces.append(line[:-1])
        else:
            pieces = [value[i:i + 76] for i in range(0, len(value), 76)]
        joined = "\n".join(inner + json.dumps(p, ensure_ascii=False) for p in pieces)
        return f"(\n{joined}\n{pad})"
    return flat if flat is not None else repr(value)


def _flat(value: object) -> str | None:
    """The one-line source of a literal (None for a type this module never writes)."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, dict):
        flats = {k: _flat(v) for k, v in value.items()}
        if any(f is None for f in flats.values()):
            return None
        return "{" + ", ".join(f"{json.dumps(k)}: {f}" for k, f in flats.items()) + "}"
    if isinstance(value, list | tuple):
        parts = [_flat(v) for v in value]
        return None if None in parts else "[" + ", ".join(parts) + "]"
    return None


def _salt(exercise_id: str, effect: Effect) -> str:
    # Derived, not random, so the same measurements give the same file byte for byte. The salt
    # is public either way (graders/predict/keys.py says what that protects and what not).
    blob = json.dumps([GENERATOR, exercise_id, effect.knob.name, effect.measurements()],
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _letters(exercise_id: str, effect: Effect) -> dict[str, str]:
    """Which letter each outcome gets ("effect", "opposite", "none"), shuffled per candidate so
    the answer is not always the same letter (seeded: same inputs, same order)."""
    outcomes = ["effect", "opposite", "none"]
    random.Random(f"{exercise_id}:{effect.knob.name}:{effect.metric.key}").shuffle(outcomes)
    return dict(zip(outcomes, "ABC", strict=True))


def _numbers(effect: Effect, changed: str) -> list[tuple[str, str, str]]:
    """The asked metric for both runs, then two companions a reviewer will want beside it."""
    labels = {"toy_diffusion_ring_hit": "ring_hit (share within 0.2 of the ring)",
              "toy_diffusion_mean_radius": "diffusion samples' mean radius",
              "toy_final_loss": "final training loss",
              "toy_regress_mean_radius": "regression samples' mean radius"}
    asked = effect.metric.key
    keys = [asked] + [k for k in ("toy_diffusion_ring_hit", "toy_diffusion_mean_radius",
                                  "toy_final_loss") if k != asked][:2]
    return [(f"{who}: {labels.get(key, key)}", run, key) for key in keys
            for who, run in (("base", BASE), (effect.knob.flag_text, changed))]


def explanation_text(effect: Effect) -> str:
    mech = effect.knob.asks[effect.metric.key]
    why = mech.falls if effect.sign < 0 else mech.rises
    vals = ", ".join(f"{b:.3g} -> {c:.3g}" for b, c in zip(effect.base, effect.changed,
                                                         strict=True))
    return (f"Measured on the reference at seeds {SEEDS[0]}-{SEEDS[-1]} ({BASE_TEXT}, then "
            f"with {effect.knob.flag_text}): {effect.metric.name} went {vals}. It "
            f"{effect.verb} at every seed, by at least {effect.smallest:.3g}; two runs that "
            f"differ only by their seed noise differ by about {effect.sigma_pair:.2g} (one "
            f"standard deviation). Why: {why}.")


def candidate_source(exercise_id: str, effect: Effect) -> tuple[str, str, str]:
    """(file name, Python source, intended letter) of the candidate for `effect`."""
    knob, metric = effect.knob, effect.metric
    letters = _letters(exercise_id, effect)
    mech = knob.asks[metric.key]
    t, limit = effect.threshold, effect.no_change_limit
    falls_letter = letters["effect"] if effect.sign < 0 else letters["opposite"]
    rises_letter = letters["opposite"] if effect.sign < 0 else letters["effect"]
    # A sentence starts with a capital, unless it starts with a metric's own name (ring_hit).
    name = metric.name if "_" in metric.name else metric.name[0].upper() + metric.name[1:]
    choices = {
        falls_letter: f"{name} {metric.falls} by {t:g} or more: {mech.falls}.",
        rises_letter: f"{name} {metric.rises} by {t:g} or more: {mech.rises}.",
        letters["none"]: f"No real change ({metric.name} moves by less than {limit:g} either "
                         f"way): {mech.none}.",
    }
    choices = dict(sorted(choices.items()))
    intended = letters["effect"]
    salt = _salt(exercise_id, effect)
    meta = {
        "id": exercise_id,
        "title": f"Predict, then run: {knob.title}",
        "kind": "predict",
        "points": 1,
        "prompt": (f"The ring toy runs twice. The first run uses the exercise configuration "
                   f"({BASE_TEXT}). The second changes one thing: {knob.change}. Everything "
                   f"else stays the same: data, training budget, seed. We compare "
                   f"{metric.description}. Which outcome do you expect?"),
        "hint": knob.hint,
        "choices": choices,
        "answer_salt": salt,
        "answer_sha256": answer_digest(exercise_id, salt, intended),
        "explanation_sealed": seal(explanation_text(effect), exercise_id, salt, intended),
    }
    changed = knob.name
    runs = {BASE: run_spec(None, 0), changed: run_spec(knob, 0)}
    numbers = _numbers(effect, changed)
    predicates = ", ".join(f"{json.dumps(letter)}: {fn}" for letter, fn in sorted(
        [(falls_letter, "falls"), (rises_letter, "rises"), (letters["none"], "no_real_change")]))
    claimed = "falls" if effect.sign < 0 else "rises"
    file_name = f"{exercise_id}_predict_{knob.name}.py"
    source = render(TEMPLATES / "predict_candidate.py.j2", exercise_id=exercise_id, knob=knob,
                    metric=metric, generator=GENERATOR, exercise=_literal(meta),
                    runs=_literal(runs), numbers=_literal([list(n) for n in numbers]),
                    changed=json.dumps(changed), metric_key=json.dumps(metric.key),
                    base=json.dumps(BASE), threshold=repr(t), limit=repr(limit),
                    threshold_text=f"{t:g}", limit_text=f"{limit:g}",
                    predicates=f"{{{predicates}}}",
                    claims=f"{{{json.dumps(intended)}: [{claimed}]}}")
    return file_name, source, intended


def draft_record(effect: Effect, overlaps: list[dict]) -> dict:
    """What the generator changed and the measurements that qualified the candidate (its
    direction is the answer), for the instructor alone: graders/authoring/draft/record.py writes it
    beside the draft, never into the exercise file."""
    knob = effect.knob
    record = {"generator": GENERATOR, "kind": "predict",
              "knob": {"name": knob.name, "flags": list(knob.flags), "config": knob.config,
                       "base": list(BASE_ARGV)},
              "measurements": effect.measurements(), "overlaps": list(overlaps)}
    if overlaps:
        record["overlap_note"] = overlap_text(overlaps)
    return record


def authoring_problems(path: Path, runs: dict[str, list[dict]], knob: Knob,
                       intended: str) -> list[str]:
    """The authoring check of graders.authoring.predict_claims on a written file, with the
    sweep's own measurements (the very runs its RUNS describe, at seeds 0-4): [] when sound."""
    from graders.authoring.predict_claims import (
        explanation,
        false_claims,
        intended_choices,
        outcome_of,
        overlapping_choices,
    )
    from graders.predict.exercise import load_exercise
    ex = load_exercise(path)
    problems = []
    if intended_choices(ex) != [intended]:
        problems.append(f"the answer hash matches {intended_choices(ex)}, not [{intended}]")
    if not explanation(ex, intended):
        problems.append("the sealed explanation does not open with the intended choice")
    overlap = overlapping_choices(ex)
    if overlap is not None:
        problems.append(f"choices {overlap[1]} hold together on {overlap[0]}")
    for seed, b, c in zip(SEEDS, runs[BASE], runs[knob.name], strict=True):
        outcome = outcome_of(ex, seed, {BASE: b, knob.name: c})
        if outcome.holding != [intended]:
            problems.append(f"seed {seed}: holding {outcome.holding}, not [{intended}]")
        elif false_claims(ex, intended, outcome.metrics):
            problems.append(f"seed {seed}: the claims fail")
    return problems


def _write_new(path: Path, text: str) -> None:
    """Write a file that must not exist yet, atomically: a temporary sibling, hard-linked into
    place (the link fails if someone made the file meanwhile), then the temporary removed."""
    create_atomic(path, text.encode("utf-8"))


# ---- the command -----------------------------------------------------------------------------
@dataclasses.dataclass
class Row:
    knob: Knob
    effect: Effect | None       # the metric asked about (the first that qualifies), or None
    best: Effect                # the largest margin, shown when nothing qualified
    verdict: str = ""
    rank: int | None = None
    overlaps: list[dict] = dataclasses.field(default_factory=list)  # overlaps_of

    @property
    def shown(self) -> Effect:
        return self.effect or self.best


def table(rows: list[Row]) -> str:
    head = ("rank", "knob", "flag", "metric", "change at seeds 0-4", "band", "margin",
            "threshold", "sure", "verdict")
    lines = []
    for row in rows:
        e = row.shown
        lines.append((str(row.rank) if row.rank else "-", row.knob.name, row.knob.flag_text,
                      e.metric.key, " ".join(f"{d:+.3f}" for d in e.deltas), f"{e.band:.3f}",
                      f"{e.margin:.2f}", f"{e.threshold:g}" if e.sign else "-",
                      f"{e.sureness:.1f}" if e.sign else "-",
                      row.verdict + (f" ({overlap_text(row.overlaps)})" if row.overlaps
                                     else "")))
    widths = [max(len(x[i]) for x in [head, *lines]) for i in range(len(head) - 1)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    return "\n".join(fmt.format(*x) for x in [head, *lines])


def sweep(knob_names: list[str], root: Path, dry_run: bool,
          say=print) -> tuple[list[Row], list[Path]]:
    """Measure, decide, rank and (unless dry_run) write. (rows in ranked order, files written)."""
    knobs = [KNOBS[n] for n in knob_names]
    runs = measure(knobs)
    rows = []
    for knob in knobs:
        found = effects(knob, runs)
        chosen = next((e for e in found if e.qualifies), None)
        best = max(found, key=lambda e: (e.sign != 0, min(e.margin / MARGIN,
                                                          e.sureness / SURENESS)))
        row = Row(knob, chosen, best)
        if chosen is None:
            row.verdict = f"rejected: {best.why_not()}"
        else:
            dup = duplicate_of(knob, runs, root)
            row.verdict = f"duplicate of {dup}: not written" if dup else "candidate"
            row.overlaps = [] if dup else overlaps_of(knob, root)
        rows.append(row)
    # Teaching value, as far as it is measured: the surest effect first (the mean change beyond
    # the threshold, in seed-to-seed standard deviations), so a learner's one-seed run, and
    # any seed not measured here, lands on the intended choice most surely.
    kept = sorted((r for r in rows if r.verdict == "candidate"), key=lambda r: -r.effect.sureness)
    rest = [r for r in rows if r.verdict != "candidate"]
    rest.sort(key=lambda r: (not r.verdict.startswith("duplicate"), -r.shown.sureness))
    written: list[Path] = []
    for rank, row in enumerate(kept, 1):
        row.rank = rank
        if dry_run:
            row.verdict = "candidate (dry run: not written)"
            continue
        exercise_id = free_ids(root, 1)[0]
        name, source, intended = candidate_source(exercise_id, row.effect)
        with tempfile.TemporaryDirectory(prefix="z2r-draft-") as tmp:
            trial = Path(tmp) / name
            trial.write_text(source, encoding="utf-8")
            with contextlib.redirect_stderr(io.StringIO()):
                problems = authoring_problems(trial, runs, row.knob, intended)
        if problems:
            row.verdict = "failed the authoring check: " + "; ".join(problems)
            continue
        path = root / "exercises" / "suggested" / name
        # The record first: a file without its record would read as a person's exercise.
        write_record(root, exercise_id, name, draft_record(row.effect, row.overlaps))
        _write_new(path, source)
        written.append(path)
        row.verdict = f"drafted {exercise_id}: exercises/suggested/{name}"
    return kept + rest, written


def draft_predict(args) -> int:
    """The `draft predict` entry (graders/cli.py). Exit 0/1/2 as in the module docstring."""
    root = Path(getattr(args, "root", None) or Path(__file__).resolve().parents[2])
    name = getattr(args, "knob", None)
    if name is not None and name not in KNOBS:
        print(f"error: no knob {name!r}; the knobs are: {', '.join(KNOBS)}", file=sys.stderr)
        return EXIT_USAGE
    names = [name] if name else list(KNOBS)
    dry_run = bool(getattr(args, "dry_run", False))
    try:
        rows, written = sweep(names, root, dry_run)
    except RunProblem as err:
        print(f"error: a reference run failed, nothing was written:\n{err}", file=sys.stderr)
        return EXIT_USAGE
    except (MetadataError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"draft predict ({GENERATOR}): {len(names)} knob(s), seeds "
          f"{SEEDS[0]}-{SEEDS[-1]}, runs in {store_dir()}")
    print(table(rows))
    drafted = [r for r in rows if r.rank]
    print(f"\nA knob qualifies when every seed moves the metric the same way, the smallest "
          f"change is at least {MARGIN:g} noise bands (margin; band: {NOISE_SIGMAS:g} sigma_pair "
          "at the exercise configuration, or the metric's floor) and the mean change clears "
          f"the threshold by at least {SURENESS:g} standard deviations across seeds (sure).")
    if written:
        print("Written (candidates, pending promotion): " + ", ".join(
            p.relative_to(root).as_posix() for p in written) + "; each one's record (the "
            "knob and its measured direction: the answer) is in exercises/drafts/, for you, "
            "not the learners.")
        print("Review one:  python -m graders promote EX --dry-run")
    return EXIT_OK if drafted and (written or dry_run) else EXIT_FAIL
