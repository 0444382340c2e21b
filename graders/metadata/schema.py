"""The schema of the EXERCISE literal (and of a draft's record): the keys it must and may hold,
each optional key with the one line that says who reads it, and `validate`, which refuses an
unknown key, a wrong type or a missing value, naming the file and line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from .files import MetadataError

KINDS = ("predict", "bughunt", "completion")
MODULE_PATTERN = re.compile(r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)+$")
FINGERPRINT = re.compile(r"[0-9a-f]{64}")
_REQUIRED = {"id": str, "title": str, "kind": str, "prompt": str, "hint": str}
# Every other key an EXERCISE literal may hold, and who reads it. A key outside this table is
# refused (a misspelt "hnit" or "time_limt_s" would otherwise be ignored without a word).
_OPTIONAL = {
    "points": "the exercise's points (required; checked below)",
    "version": "bumped when the exercise changes meaning: results and journals name it",
    "choices": "predict: {LETTER: text}",
    "answer_salt": "predict: the salt of answer_sha256",
    "answer_sha256": "predict: the salted digest of the intended letter",
    "explanation_sealed": "predict: the explanation, sealed until a run shows the outcome",
    "function": "bughunt/completion: the name the learner writes",
    "grader": "bughunt/completion: the module whose SUITE grades it, or an agreement grader",
    "reference": "bughunt/completion: the reference function the graded one stands for",
    "rubric": "bughunt/completion: the weighted items of understanding (properties/rubric.py)",
    "stub": "bughunt: the shipped file's fingerprint",
    "reflection": "the written answer: {variable, question, model_answer}",
    "effort": "the page's estimate: {reading_minutes, runs}",
    "visibility": "when Gradescope shows a check",
    "time_limit_s": "seconds one call of the learner's function may take (default: Limits.call_s)",
    "check_budget_s": "the promotion gate's CPU budget for one check (default: per kind)",
}
# Gradescope's visibility values (its autograder specification): when a learner sees a check.
# EXERCISE["visibility"] is one of them for every check of the exercise, or
# {"default": V, "checks": {CHECK_KEY: V, ...}}; absent, every check is "visible" (a learner
# can run the same checks locally with `pytest -k EX`, so hiding them rarely hides anything).
VISIBILITIES = ("visible", "after_due_date", "after_published", "hidden")
DEFAULT_VISIBILITY = "visible"
_MISSING = object()


def validate(path: Path, meta: Any, line: int = 1) -> dict:
    """Check an EXERCISE literal; return it, or raise MetadataError saying what to fix."""
    where = f"{path}:{line}"
    if not isinstance(meta, dict):
        raise MetadataError(f"{where}: EXERCISE must be a dict, not {type(meta).__name__}")
    problems = [*_key_problems(meta), *_kind_problems(meta), *_option_problems(meta),
                *_visibility_problems(meta.get("visibility", DEFAULT_VISIBILITY))]
    if problems:
        raise MetadataError(f"{where}: EXERCISE: " + "; ".join(problems))
    return meta


def _key_problems(meta: dict) -> list[str]:
    """Unknown keys, missing ones, and the numbers every exercise has."""
    problems = []
    for key in meta:
        if key not in _REQUIRED and key not in _OPTIONAL:
            import difflib
            near = difflib.get_close_matches(str(key), [*_REQUIRED, *_OPTIONAL], n=1)
            problems.append(f"unknown key {key!r}" + (f" (did you mean {near[0]!r}?)"
                                                       if near else ""))
    for key in ("time_limit_s", "check_budget_s"):
        value = meta.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not 0 < value <= 3600):
            problems.append(f"{key!r} must be a number of seconds in (0, 3600], not {value!r}")
    version = meta.get("version")
    if version is not None and (isinstance(version, bool) or not isinstance(version, int)
                                or version < 1):
        problems.append(f"'version' must be a whole number >= 1, not {version!r}")
    for key, kind in _REQUIRED.items():
        if key not in meta:
            problems.append(f"missing {key!r}")
        elif not isinstance(meta[key], kind) or (kind is str and key != "hint"
                                                 and not meta[key].strip()):
            problems.append(f"{key!r} must be a non-empty {kind.__name__}")
    points = meta.get("points", _MISSING)
    if points is _MISSING:
        problems.append("missing 'points'")
    elif isinstance(points, bool) or not isinstance(points, (int, float)) or not points > 0:
        problems.append(f"'points' must be a positive number, not {points!r}")
    return problems


def _kind_problems(meta: dict) -> list[str]:
    """What the exercise's kind asks for: choices, or a function and its grader."""
    problems = []
    kind = meta.get("kind")
    if isinstance(kind, str) and kind not in KINDS:
        problems.append(f"'kind' must be one of {', '.join(KINDS)}, not {kind!r}")
    if kind == "predict":
        choices = meta.get("choices")
        if not isinstance(choices, dict) or len(choices) < 2 or not all(
                isinstance(k, str) and isinstance(v, str) and v.strip()
                for k, v in choices.items()):
            problems.append("a predict exercise needs 'choices': {\"A\": text, \"B\": text, ...}")
    elif kind in ("bughunt", "completion"):
        function = meta.get("function")
        if not isinstance(function, str) or not function.isidentifier():
            problems.append(f"a {kind} exercise needs 'function': the name the learner writes")
        grader = meta.get("grader")
        agreement = isinstance(grader, dict) and grader.get("kind") == "agreement" and all(
            isinstance(grader.get(k), str) and grader[k].isidentifier()
            for k in ("reference", "region"))
        if not agreement and not (isinstance(grader, str) and MODULE_PATTERN.match(grader)):
            problems.append(f"a {kind} exercise needs 'grader': the module whose SUITE grades "
                            "it, e.g. \"graders.properties.forward_noise\", or {\"kind\": "
                            "\"agreement\", \"reference\": NAME, \"region\": REGION}")
    reference = meta.get("reference")
    if reference is not None and not (kind in ("bughunt", "completion")
                                      and isinstance(reference, str) and reference.isidentifier()):
        problems.append("'reference' is for a bughunt or completion exercise: the name of the "
                        "reference function the graded one stands for, e.g. \"q_sample\"")
    stub = meta.get("stub")
    if stub is not None and not (kind == "bughunt" and isinstance(stub, str)
                                 and FINGERPRINT.fullmatch(stub)):
        problems.append("'stub' is for a bughunt exercise: the shipped file's fingerprint, "
                        "64 hex digits (graders.metadata.code_fingerprint)")
    return problems


def _option_problems(meta: dict) -> list[str]:
    """The optional structured keys: effort and reflection."""
    problems = []
    effort = meta.get("effort")
    if effort is not None and not (
            isinstance(effort, dict) and set(effort) <= {"reading_minutes", "runs"}
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0
                    for v in effort.values())):
        problems.append("'effort' must be {\"reading_minutes\": N, \"runs\": N} (numbers >= 0)")
    reflection = meta.get("reflection")
    if reflection is not None and not (
            isinstance(reflection, dict) and isinstance(reflection.get("variable"), str)
            and reflection["variable"].isidentifier()
            and isinstance(reflection.get("question"), str)):
        problems.append("'reflection' must be {\"variable\": NAME, \"question\": text}")
    return problems


def _visibility_problems(value: Any) -> list[str]:
    allowed = ", ".join(repr(v) for v in VISIBILITIES)
    shape = ("'visibility' must be one of " + allowed + ", or {\"default\": V, \"checks\": "
             "{CHECK_KEY: V}}")
    if isinstance(value, str):
        return [] if value in VISIBILITIES else [f"{shape}; not {value!r}"]
    if not isinstance(value, dict) or not set(value) <= {"default", "checks"}:
        return [f"{shape}; not {value!r}"]
    problems = []
    if "default" in value and value["default"] not in VISIBILITIES:
        problems.append(f"'visibility' default must be one of {allowed}, not "
                        f"{value['default']!r}")
    checks = value.get("checks", {})
    if not isinstance(checks, dict):
        problems.append(f"'visibility' checks must be a dict {{CHECK_KEY: V}}, not {checks!r}")
    else:
        for key, seen in checks.items():
            if not isinstance(key, str) or not key.isidentifier():
                problems.append(f"'visibility' checks: {key!r} is not a check key (such as "
                                "'agrees_with_reference')")
            elif seen not in VISIBILITIES:
                problems.append(f"'visibility' of check {key!r} must be one of {allowed}, not "
                                f"{seen!r}")
    return problems


def validate_draft(path: Path, draft: Any, line: int = 1) -> dict:
    """Check a DRAFT literal; return it, or raise MetadataError saying what to fix."""
    where = f"{path}:{line}: DRAFT"
    if not isinstance(draft, dict):
        raise MetadataError(f"{where} must be a dict, not {type(draft).__name__}")
    problems = []
    if not isinstance(draft.get("generator"), str) or not draft["generator"].strip():
        problems.append("'generator' must name the generator and its version")
    what = {"bughunt": "mutation", "predict": "knob"}.get(draft.get("kind"))
    if what is None:
        problems.append(f"'kind' must be 'bughunt' or 'predict', not {draft.get('kind')!r}")
    elif not isinstance(draft.get(what), dict):
        problems.append(f"a {draft['kind']} draft needs {what!r}: a dict saying what was changed")
    if not isinstance(draft.get("measurements"), dict) or not draft["measurements"]:
        problems.append("'measurements' must be a non-empty dict: what qualified the draft")
    if problems:
        raise MetadataError(f"{where}: " + "; ".join(problems))
    return draft
