"""The candidate `draft predict` (sweep.py) writes for a qualifying knob: the exercise file
(templates/predict_candidate.py.j2: the choices, the salted answer, the sealed
explanation), its record for the instructor (the measurements; their direction is the
answer), and the authoring check of graders.authoring.predict_claims on the sweep's own
runs."""

from __future__ import annotations

import hashlib
import json
import random
from pathlib import Path

from graders.authoring.draft.knobs import BASE_ARGV, BASE_TEXT, Knob
from graders.authoring.draft.record import overlap_text
from graders.authoring.draft.sweep_effects import BASE, SEEDS, Effect, run_spec
from graders.authoring.templating import render
from graders.predict.keys import answer_digest, seal

GENERATOR = "draft predict 1"   # the command that drafted it, and its version
TEMPLATES = Path(__file__).resolve().parent / "templates"   # the exercise files it writes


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
