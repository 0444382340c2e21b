"""results.json for one submission, in Gradescope's autograder format
(https://gradescope-autograders.readthedocs.io/en/latest/specs/): every field the
specification defines is used on purpose, none it does not define is written. One test per
rubric item or check, each shown when its exercise's metadata says (EXERCISE["visibility"]),
an exercise's report held back while any of its checks is."""

from __future__ import annotations

import math

from graders.metadata import Exercise
from graders.results import ExerciseResult, json_safe

# Gradescope's visibilities, from least to most restrictive (stdout takes the strictest).
STRICTNESS = {"visible": 0, "after_due_date": 1, "after_published": 2, "hidden": 3}


# ---- results.json ----------------------------------------------------------------------------
def check_keys(exercise: Exercise, result: ExerciseResult) -> list[list[str] | None]:
    """The property keys behind each of `result.tests`: a rubric item's checks
    (graders/properties/rubric.py), or None where a test stands for no check (a predict
    exercise, or one that could not be graded has one test standing for all its checks)."""
    if exercise.kind == "predict":
        return [None] * len(result.tests)
    try:
        from graders.grading import suite_for
        from graders.properties import rubric
        properties = suite_for(exercise).properties
        titles = {p.key: p.title for p in properties}
        items = rubric.items(exercise.meta, titles, float(exercise.points))
    except Exception:  # an unloadable suite already shows as an error result
        return [None] * len(result.tests)
    by_title = {i.title: list(i.checks) for i in items}
    return [by_title.get(t.name) for t in result.tests]


def _visibility(exercise: Exercise, checks: list[str] | None) -> str:
    """A test's visibility: the strictest of its checks' (the exercise's default without)."""
    return _strictest([exercise.visibility(k) for k in checks]) if checks \
        else exercise.visibility(None)


def _strictest(values: list[str]) -> str:
    return max(values, key=STRICTNESS.__getitem__) if values else "visible"


def _exercise_line(result: ExerciseResult) -> str:
    return f"{result.exercise} — {result.title}" if result.title else result.exercise


def gradescope_autograder_results(exercises: list[Exercise], found: dict[str, ExerciseResult],
                                  sandbox: str, isolation_text: str, seconds: float,
                                  shown: str = "", notes: list[str] | None = None) -> dict:
    """One results.json object in Gradescope's autograder format: every field its
    specification defines is used on purpose, none it does not define is written. `sandbox`:
    how learner code was isolated, for extra_data; `isolation_text`: the same, said to the
    learner."""
    tests: list[dict] = []
    lines: list[str] = []
    visible_points = [0.0, 0.0]
    deferred = False
    errors = []
    for exercise in exercises:
        result = found[exercise.id]
        keys = check_keys(exercise, result)
        seen = [_visibility(exercise, k) for k in keys]
        deferred |= not all(v == "visible" for v in seen)
        for entry in _check_entries(exercise, result, keys, seen):
            tests.append(entry)
            if entry["visibility"] == "visible":
                visible_points[0] += entry["score"]
                visible_points[1] += entry["max_score"]
        report, text = _exercise_report(exercise, result, seen)
        tests += report
        lines += text
        if result.state == "error":
            errors.append(exercise.id)
    head = [*_head(exercises, found, errors, deferred, visible_points), isolation_text,
            *([f"Graded the folder {shown}/ of your upload."] if shown else []), *(notes or [])]
    score = round(sum(found[e.id].score for e in exercises), 6)
    total = round(sum(found[e.id].max_score for e in exercises), 6)
    stdout_visibility = _strictest([t["visibility"] for t in tests])
    extra = {e.id: {"state": found[e.id].state, "kind": e.kind, **found[e.id].extra_data,
                    "max_score": found[e.id].max_score} for e in exercises}
    return json_safe({  # names and records are the submission's: strict JSON whatever they hold
        "score": score,
        "execution_time": max(1, math.ceil(seconds)),
        "output": "\n".join(head + lines).strip() + "\n",
        "output_format": "text",
        "test_output_format": "text",
        "test_name_format": "text",
        "visibility": "visible",
        # The log names every check, so it is shown no sooner than the most hidden one.
        "stdout_visibility": stdout_visibility,
        "extra_data": {"max_score": total, "sandbox": sandbox, "exercises": extra},
        "tests": tests,
    })


def _check_entries(exercise: Exercise, result: ExerciseResult, keys: list, seen: list[str]
                   ) -> list[dict]:
    """The exercise's tests in results.json, one per rubric item or check."""
    entries = []
    for index, (test, key, visibility) in enumerate(zip(result.tests, keys, seen, strict=True),
                                                    start=1):
        name = test.name if test.name.startswith(exercise.id) else f"{exercise.id}: {test.name}"
        # Gradescope's status follows the points (a check that held in a not-attempted
        # exercise earned nothing, so it is not "passed").
        status = "passed" if test.passed and test.score >= test.max_score else "failed"
        tags = [exercise.id, exercise.kind, *(key or ["grading"])]
        if result.state == "error":
            tags.append("grader-error")
        if result.extra_data.get("timed_out"):
            tags.append("timed-out")
        entries.append({"name": name, "number": f"{exercise.number}.{index}",
                        "score": test.score, "max_score": test.max_score, "status": status,
                        "output": test.output, "tags": tags, "visibility": visibility,
                        "extra_data": {"exercise": exercise.id, "check": key,
                                       "state": result.state}})
    return entries


def _exercise_report(exercise: Exercise, result: ExerciseResult, seen: list[str]
                     ) -> tuple[list[dict], list[str]]:
    """(the report's own test entry when some checks are shown later, the exercise's lines in
    the output)."""
    lines = ["", _exercise_line(result)]
    entries = []
    if all(v == "visible" for v in seen):
        lines.append(f"  {result.summary()}")
        # The message once: an exercise graded as one test already shows it there.
        if result.message and not (len(result.tests) == 1 and result.tests[0].output.strip()
                                   == result.message.strip()):
            lines += ["  " + line if line else "" for line in result.message.splitlines()]
        elif result.message:
            lines.append(f"  {result.message.strip().splitlines()[0]} (details in its test "
                         "below)")
    else:
        later = sum(v != "visible" for v in seen)
        lines.append(f"  {len(seen) - later} of its {len(seen)} checks are shown now; the "
                     "others, and this exercise's report, when your instructor releases them.")
        # Its report goes into an entry of its own, shown when its strictest check is.
        entries.append({"name": f"{exercise.id}: report", "number": f"{exercise.number}.0",
                        "status": "passed" if result.passed else "failed",
                        "output": f"{result.summary()}\n\n{result.message}".rstrip(),
                        "tags": [exercise.id, exercise.kind, "report"],
                        "visibility": _strictest(seen),
                        "extra_data": {"exercise": exercise.id, "state": result.state}})
    if result.extra_data.get("file"):
        lines.append(f"  Graded file: {result.extra_data['file']}")
    if result.next_step and not result.passed:
        lines.append(f"  Next, on your machine: {result.next_step}")
    return entries, lines


def _head(exercises: list[Exercise], found: dict[str, ExerciseResult], errors: list[str],
          deferred: bool, visible_points: list[float]) -> list[str]:
    """The output's first lines: the chapter, grader errors, the score so far or in full."""
    done = sum(found[e.id].passed for e in exercises)
    score = round(sum(found[e.id].score for e in exercises), 6)
    total = round(sum(found[e.id].max_score for e in exercises), 6)
    head = ["Chapter 1.4, Generative Policies I: Diffusion — autograder"]
    if errors:
        head.append(f"GRADER ERROR in {', '.join(errors)}: those could not be graded (what "
                    "happened is said below). If the cause is not in your files, it is a "
                    "problem of the grading setup, not a verdict on your work: your instructor "
                    "sees it tagged grader-error and can regrade once it is fixed.")
    if deferred:
        head.append(f"{done} of {len(exercises)} exercises graded complete so far; the checks "
                    f"shown now give {visible_points[0]:g} of their {visible_points[1]:g} "
                    "points. Some checks are shown after the due date (or when grades are "
                    "published).")
    else:
        head.append(f"{done} of {len(exercises)} exercises complete: {score:g} of {total:g} "
                    "points.")
    return head

