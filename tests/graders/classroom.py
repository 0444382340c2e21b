"""A synthetic class for grading tests and the batch benchmark: submissions built from the
stored variants (correct, wrong, hostile), prediction records, and the mix a real class holds
(`make_class`). Used by tests/graders/instructor/test_batch.py and test_autograder.py,
tests/graders/test_trusted_grading.py and bench/batch.py."""

from __future__ import annotations

import functools
import json
from pathlib import Path

from tests import ROOT

VARIANTS = ROOT / "exercises" / "solutions"
FILES = {"ex3": "ex3_bughunt_forward_noise.py", "ex4": "ex4_completion_reverse_step.py"}
RUNS = {"ex1": ["toy"], "ex2": ["full", "few_steps"]}

HARD_HANG = '''
import signal


def {name}(*args):
    signal.pthread_sigmask(signal.SIG_BLOCK, {{signal.SIGALRM}})  # the alarm never arrives
    while True:
        pass
'''
SEGFAULT = '''
import ctypes


def {name}(*args):
    ctypes.string_at(0)  # a real invalid read (the child is its sandbox's PID 1: a signal it
                         # sent itself, as faulthandler._sigsegv does, would be ignored)
'''
OS_EXIT = '''
import os


def {name}(*args):
    os._exit(3)
'''
PY_HANG = '''
def {name}(*args):
    while True:
        pass
'''
NETWORK = '''
import socket


def {name}(*args):
    socket.create_connection(("192.0.2.1", 80), timeout=1)
'''
SYNTAX_ERROR = "def {name}(x0, noise, acp)\n    return x0\n"
FUNCTIONS = {"ex3": "forward_noise", "ex4": "reverse_posterior_mean"}


def variant(exercise: str, name: str) -> str:
    return (VARIANTS / exercise / f"{name}.py").read_text(encoding="utf-8")


def stub(exercise: str) -> str:
    return (ROOT / "exercises" / "suggested" / FILES[exercise]).read_text(encoding="utf-8")


def code(exercise: str, kind: str) -> str:
    """The text of one submitted file: a stored variant name, or one of the hostile kinds."""
    templates = {"hard_hang": HARD_HANG, "segfault": SEGFAULT, "os_exit": OS_EXIT,
                 "py_hang": PY_HANG, "network": NETWORK, "syntax_error": SYNTAX_ERROR}
    if kind == "stub":
        return stub(exercise)
    if kind in templates:
        return templates[kind].format(name=FUNCTIONS[exercise])
    return variant(exercise, kind)


@functools.cache
def real_outcome(exercise: str) -> str | None:
    """The outcome of the exercise's own runs, as the grader measures it (graders.predict.
    rerun: the run store's runs, made once per session and shared with every grader)."""
    from graders.predict.exercise import load_exercise, measured_outcome
    from graders.predict.rerun import own_runs
    ex = load_exercise(exercise)
    return measured_outcome(ex, {n: r.metrics for n, r in own_runs(ex.runs).items()})[0]


def wrong_choice(exercise: str) -> str:
    return next(c for c in "ABC" if c != real_outcome(exercise))


def record(sub: Path, exercise: str, kind: str, choice: str = "B", outcome: str | None = None,
           numbers: dict | None = None) -> None:
    """A learner's prediction record: checked (settled by runs after it), predicted (never
    checked), corrupt (not JSON) or edited (a letter changed by hand). `outcome`: what the
    check says it measured (by default what the grader's own run measures: an honest record);
    `numbers`: the numbers it says it measured (none by default)."""
    from graders.predict.state import new_state, save_state, state_path
    if kind in ("checked", "edited") and outcome is None:
        outcome = real_outcome(exercise)
    directory = sub / ".z2r"
    if kind == "corrupt":
        path = state_path(exercise, directory)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text('{"schema": 1, "history": [', encoding="utf-8")
        return
    state = new_state(exercise, directory)
    event = state.add_prediction(choice)
    if kind in ("checked", "edited"):
        t = event["time_ns"] + 10**9
        state.add_check({
            "prediction_hash": event["hash"], "prediction": choice, "outcome": outcome,
            "holding": [outcome], "matched": outcome == choice, "outcome_is_intended": True,
            "numbers": numbers or {},
            "runs": {name: {"dir": f"outputs/exercises/{exercise}/{name}",
                            "metrics_sha256": "0" * 64, "started_ns": t,
                            "finished_ns": t + 4 * 10**9, "source": "graders",
                            "code_sha256": "0" * 64, "wall_time_s": 4.0}
                     for name in RUNS[exercise]}}, now_ns=t + 5 * 10**9)
    save_state(state)
    if kind == "edited":
        path = state_path(exercise, directory)
        data = json.loads(path.read_text(encoding="utf-8"))
        data["history"][0]["choice"] = "A" if choice != "A" else "C"
        path.write_text(json.dumps(data), encoding="utf-8")


def submission(sub: Path, ex3: str | None, ex4: str | None, ex1: str | None = None,
               ex2: str | None = None, *, nested: bool = False) -> None:
    """One learner's folder; None leaves that exercise out."""
    sub.mkdir(parents=True)
    folder = sub / "exercises" / "suggested" if nested else sub
    folder.mkdir(parents=True, exist_ok=True)
    for exercise, kind in (("ex3", ex3), ("ex4", ex4)):
        if kind is not None:
            (folder / FILES[exercise]).write_text(code(exercise, kind), encoding="utf-8")
    for exercise, kind in (("ex1", ex1), ("ex2", ex2)):
        if kind is not None:  # checked: the right prediction; checked_wrong: a wrong one
            choice = wrong_choice(exercise) if kind == "checked_wrong" else \
                real_outcome(exercise) if kind == "checked" else "B"
            record(sub, exercise, "checked" if kind == "checked_wrong" else kind, choice)


WRONG3 = ["wrong_swapped", "wrong_no_roots", "wrong_sign", "wrong_one_minus_root",
          "wrong_offset", "wrong_in_place"]
WRONG4 = ["wrong_swapped", "wrong_sign", "wrong_returns_x0", "wrong_ddim", "wrong_alpha_no_root",
          "wrong_clamped"]


def make_class(directory: Path, count: int) -> dict[str, str]:
    """`count` submissions named s001, s002, ...; returns {name: what it holds}."""
    plan = {}
    for i in range(count):
        name = f"s{i + 1:03d}"
        slot = i % 10
        wrong3, wrong4 = WRONG3[i % len(WRONG3)], WRONG4[i % len(WRONG4)]
        if slot in (0, 1, 2):
            spec = ("solution", "solution", "checked", "checked")
        elif slot in (3, 4):
            spec = (wrong3, wrong4, "checked_wrong", "predicted")
        elif slot == 5:
            spec = ("solution", None, None, None)
        elif slot == 6:
            spec = (None, None, None, None)
        elif slot == 7:
            spec = ("syntax_error", "stub", "corrupt", "checked")
        elif slot == 8:
            spec = ("os_exit", "segfault", "checked", "edited")
        else:
            spec = ("py_hang", "hard_hang" if i == 9 else "solution", "predicted", None)
        submission(directory / name, *spec, nested=slot == 1)
        plan[name] = "/".join(str(s) for s in spec)
    return plan


LMS_ROSTER = """folder,sis_id,login,name,section
alice,1001,alice@u.edu,"Smith, Alice",A
bob,1002,bob@u.edu,Bob,A
=1+1,1003,eq@u.edu,"=HYPERLINK(""http://x"")",B
erin,1004,erin@u.edu,Erin,B
carol,1005,carol@u.edu,Carol,B
carol,1006,carol2@u.edu,Carol Two,B
zed,1004,zed@u.edu,Zed,B
"""


def lms_class(directory: Path) -> Path:
    """A small class for the gradebook and shard tests, cheap to grade (two code files): a
    correct and a wrong learner, a formula-looking folder name, records alone, an empty
    folder; LMS_ROSTER beside it has an unknown folder (dave), missing rows (erin, zed), a
    duplicate folder (carol) and a duplicate sis_id (1004)."""
    submission(directory / "alice", "solution", None, "checked")
    submission(directory / "bob", "wrong_sign", None, "checked_wrong")
    submission(directory / "=1+1", None, None, "predicted")
    submission(directory / "carol", None, None, "checked")
    (directory / "dave").mkdir()
    return directory
