"""`python -m graders run EX`: the chapter's ring toy with the learner's function in it.

ex3 trains the toy with the learner's `forward_noise` in place of the reference's `q_sample`;
ex4 samples with the learner's `reverse_posterior_mean` in place of `posterior_mean`. Both run
at the exercise configuration, beside the same run with the reference's function, in an
evaluator child (the learner's code runs nowhere else), and the samples are drawn as an SVG.
This is an experiment, not a grade: it works on a wrong file too, which is the point.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from graders.metadata import ROOT, TOY_ARGV, Exercise
from reference.atomic import write_text_atomic

TARGETS = {"forward_noise": ("q_sample", "training"),
           "reverse_posterior_mean": ("posterior_mean", "sampling")}
ARGV = list(TOY_ARGV)   # the exercise configuration (graders.metadata)
SHOWN = 600          # points per cloud in the picture
RUN_LIMIT_S = 90.0   # both runs take ~6 s; a hang is stopped after this
SIZE, EXTENT = 300, 1.6


def _cloud(points: Any, x0: float, colour: str) -> str:
    scale = SIZE / (2 * EXTENT)
    dots = []
    for x, y in points[:SHOWN].tolist():
        if math.isfinite(x) and math.isfinite(y) and abs(x) < EXTENT and abs(y) < EXTENT:
            dots.append(f'<circle cx="{x0 + (x + EXTENT) * scale:.1f}" '
                        f'cy="{(EXTENT - y) * scale + 30:.1f}" r="1.6"/>')
    ring = (f'<circle cx="{x0 + SIZE / 2}" cy="{SIZE / 2 + 30}" r="{scale:.1f}" fill="none" '
            'stroke="#999" stroke-dasharray="4 3"/>')
    return f'{ring}<g fill="{colour}" fill-opacity="0.6">{"".join(dots)}</g>'


def write_svg(path: Path, runs: dict, titles: dict[str, str]) -> None:
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{2 * SIZE + 20}" '
             f'height="{SIZE + 40}" font-family="sans-serif" font-size="13">',
             f'<rect width="{2 * SIZE + 20}" height="{SIZE + 40}" fill="white"/>']
    for i, (who, colour) in enumerate((("reference", "#1f77b4"), ("yours", "#d62728"))):
        x0 = i * (SIZE + 20)
        parts.append(f'<text x="{x0 + 8}" y="18">{titles[who]}</text>')
        if "samples" in runs[who]:
            parts.append(_cloud(runs[who]["samples"], x0, colour))
    parts.append("</svg>")
    write_text_atomic(path, "\n".join(parts) + "\n")


def run_with_your_code(exercise: Exercise, impl: Path | None = None,
                       out_dir: Path | None = None, say: Any = print,
                       checks: dict | None = None) -> int:
    """Run, print the two rows, write the SVG; 0 when the run happened (whatever its
    numbers), 1 when the learner's code broke it, 2 when the exercise has no toy run.
    `checks`: the checks' verdict of the same file ({"state", "summary"}, graders.learner),
    set beside what the toy shows."""
    from graders.evaluator.errors import LearnerProblem, LearnerStopped
    from graders.evaluator.process import Evaluator
    from graders.evaluator.remote import toy_runs_with
    from reference.diffusion import ring_stats
    if exercise.function not in TARGETS:
        say(f"error: {exercise.id} has no toy run (only the code exercises do: "
            f"{', '.join(sorted(TARGETS))})")
        return 2
    target, phase = TARGETS[exercise.function]
    path = Path(impl) if impl is not None else exercise.path
    shown = exercise.relpath() if impl is None else str(path)
    say(f"Training and sampling the ring toy ({' '.join(ARGV)}), once with the reference's "
        f"{target} and once with your {exercise.function} in its place ({phase}) ...")
    params = ("x0", "noise", "acp") if target == "q_sample" else \
        ("x_t", "x0", "beta_t", "acp_t", "acp_prev")
    with Evaluator({path.name: path}, reference=True) as evaluator:
        try:
            fn = evaluator.load(path.name, exercise.function, params, display=shown)
            runs = toy_runs_with(evaluator, fn, target, ARGV, seconds=RUN_LIMIT_S)
        except (LearnerProblem, LearnerStopped) as err:
            say(f"Your code could not run the toy: {getattr(err, 'message', err)}")
            return 1
    rows, titles, stats_of = [], {}, {}
    labels = {"reference": f"reference {target}", "yours": f"your {exercise.function}"}
    for who, label in labels.items():
        run = runs[who]
        if "error" in run:
            rows.append(f"  {label:<28} the run stopped: {run['error']}")
            titles[who] = f"{label}: the run stopped"
            continue
        stats = stats_of[who] = ring_stats(run["samples"])
        rows.append(f"  {label:<28} ring_hit {stats['ring_hit']:.2f}   sectors "
                    f"{stats['modes_covered']}/8   mean radius {stats['mean_radius']:.2f}   "
                    f"loss {run['loss_first']:.3f} -> {run['loss_last']:.3f}")
        titles[who] = f"{label}: ring_hit {stats['ring_hit']:.2f}"
    picture = (out_dir or ROOT / "outputs" / "exercises" / exercise.id) / "your-code.svg"
    write_svg(picture, runs, titles)
    say("\n".join(rows))
    say(f"The samples: {picture} (open it in a browser). Not a grade: pytest -k {exercise.id} "
        "grades the function.")
    blind = toy_is_blind(checks, stats_of, exercise.id)
    if blind:
        say(blind)
    return 1 if "error" in runs["yours"] else 0


# How close to the reference's ring the learner's must come to "look fine": the smallest change
# of ring_hit worth calling real (graders/authoring/draft's floor), and every sector the
# reference covers.
LOOKS_FINE_RING_HIT = 0.05


def toy_is_blind(checks: dict | None, stats: dict[str, dict], exercise_id: str = "EX") -> str:
    """The note for a function the checks fail while its toy run looks as good as the
    reference's or better: the toy cannot see this bug, the checks can. '' otherwise."""
    if not checks or checks.get("state") not in ("failing", "not_attempted") \
            or set(stats) != {"reference", "yours"}:
        return ""
    ref, yours = stats["reference"], stats["yours"]
    if yours["ring_hit"] < ref["ring_hit"] - LOOKS_FINE_RING_HIT \
            or yours["modes_covered"] < ref["modes_covered"]:
        return ""  # the toy shows something is wrong too
    better = "better than" if yours["ring_hit"] > ref["ring_hit"] + 0.005 else "as good as"
    return (f"The checks fail this function ({checks.get('summary', checks['state'])}), yet "
            f"its ring looks {better} the reference's (ring_hit {yours['ring_hit']:.2f} "
            f"against {ref['ring_hit']:.2f}, {yours['modes_covered']}/8 sectors). The toy "
            "cannot see this bug: it scores one trained model's samples on one ring at one "
            "seed, and a wrong coefficient can still land them on the ring. The checks can: "
            f"they test the function itself against the formula on many inputs (pytest -k "
            f"{exercise_id} shows which law it breaks).")
