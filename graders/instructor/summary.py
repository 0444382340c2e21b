"""The class's summary: one row per exercise (the summary CSV grade-dir and merge write beside
the gradebook), and the table printed at the end of a run. Built from the results alone."""

from __future__ import annotations

import collections
from typing import TYPE_CHECKING, Any

from graders.results import COMPLETE_STATES

if TYPE_CHECKING:
    from graders.instructor.batch import ClassResults


CSV_COLUMNS = ("exercise", "kind", "title", "submissions", "complete", "complete_rate",
               "not_attempted", "failing", "passing", "predicted", "checked", "error",
               "timed_out", "mean_score", "max_score", "check_pass_rates",
               "top_misconceptions", "hint_levels", "predictions", "predictions_checked",
               "predictions_right", "first_predictions_right", "claimed_runs_disagree")


# ---- the summary -----------------------------------------------------------------------------
def _percent(part: int, whole: int) -> str:
    return f"{100 * part / whole:.0f}%" if whole else ""


def summary_rows(results: ClassResults) -> list[dict]:
    """One row per exercise: states, pass rates per check, misconceptions, predictions."""
    rows = []
    for exercise in results.exercises:
        graded = [found[exercise.id] for found in results.by_submission.values()]
        states = collections.Counter(r.state for r in graded)
        complete = sum(r.state in COMPLETE_STATES for r in graded)
        row: dict[str, Any] = {
            "exercise": exercise.id, "kind": exercise.kind, "title": exercise.title,
            "submissions": len(graded), "complete": complete,
            "complete_rate": _percent(complete, len(graded)),
            **{s: states.get(s, 0) for s in ("not_attempted", "failing", "passing",
                                               "predicted", "checked", "error")},
            "timed_out": sum(bool(r.extra_data.get("timed_out")) for r in graded),
            "mean_score": round(sum(r.score for r in graded) / len(graded), 3) if graded else 0,
            "max_score": exercise.points,
        }
        # Only results the property checks produced (not a crash, a timeout, a missing file).
        attempted = [r for r in graded if r.state in ("failing", "passing")
                     and r.extra_data.get("failed_checks") is not None]
        if exercise.kind != "predict":
            passes: dict[str, list[int]] = {}
            for r in attempted:
                for t in r.tests:
                    passes.setdefault(t.name, [0, 0])
                    passes[t.name][0] += t.passed
                    passes[t.name][1] += 1
            row["check_pass_rates"] = "; ".join(f"{name} {_percent(p, n)}"
                                                for name, (p, n) in passes.items())
            seen = collections.Counter(m for r in graded
                                       for m in r.extra_data.get("misconceptions", []) or [])
            row["top_misconceptions"] = " | ".join(f"{m} ({n})" for m, n in seen.most_common(3))
            levels = collections.Counter(r.extra_data.get("hint_level") for r in graded
                                         if isinstance(r.extra_data.get("hint_level"), int))
            row["hint_levels"] = "; ".join(f"step {k}: {n}" for k, n in sorted(levels.items()))
        else:
            predictions = collections.Counter(r.extra_data.get("prediction") for r in graded
                                              if r.extra_data.get("prediction"))
            checked = [r for r in graded if r.state == "checked"]
            row["predictions"] = "; ".join(f"{c} {n}" for c, n in sorted(predictions.items()))
            row["predictions_checked"] = len(checked)
            row["predictions_right"] = sum(r.extra_data.get("correct") is True for r in checked)
            row["first_predictions_right"] = sum(r.extra_data.get("first_correct") is True
                                                 for r in checked)
            # records whose claimed outcome the grader's own run did not reproduce
            row["claimed_runs_disagree"] = sum(
                r.extra_data.get("claimed_run_disagrees") is True for r in graded)
        rows.append({c: row.get(c, "") for c in CSV_COLUMNS})
    return rows


def summary_text(rows: list[dict]) -> str:
    lines = []
    for row in rows:
        # every submission in exactly one of the counts: complete, not attempted, ..., error
        line = (f"{row['exercise']} ({row['kind']}): {row['complete']} of {row['submissions']} "
                f"complete ({row['complete_rate']}); not attempted {row['not_attempted']}, ")
        if row["kind"] == "predict":
            line += (f"predicted but not checked {row['predicted']}, error {row['error']}; "
                     f"predictions {row['predictions'] or 'none'}, right "
                     f"{row['predictions_right']} of {row['predictions_checked']} checked")
            if row["claimed_runs_disagree"]:
                line += (f"; claimed run disagrees {row['claimed_runs_disagree']} (the "
                         "gradebook's review column names them)")
        else:
            line += (f"failing {row['failing']} (timed out {row['timed_out']}), "
                     f"error {row['error']}")
            if row["top_misconceptions"]:
                line += f"\n    most often: {row['top_misconceptions']}"
        lines.append(line)
    return "\n".join(lines)

