"""Fixtures and scheduling shared by the project's tests (the repository-root conftest.py is
the learner's `pytest -k EX` entry; this one serves `pytest tests` only).

Expensive things are made once and shared: the kill matrix of the stored variants (once per
session, graded as the promotion gate grades it), the reference runs the instructor's tools
make (one store of runs for the session, $Z2R_RUN_STORE, which scratch repositories inherit),
and each module's own module-scoped fixtures (a scratch repository, a generator run, a class
graded in batch).

`make quick` (the edit loop) runs the tests that need no grading child, no training run, no
browser and no wheel: a test file declares what it needs with `pytestmark = pytest.mark.child`
(or `training`, `browser`, `install`; a single test with the decorator), and `make quick`
deselects those. So that a missing mark is found rather than silently slowing the loop, a
quick run fails any test that starts an evaluator, the reference program, chromium, or a
`python -m graders`/`pytest` command that grades, naming the mark it should declare.

`make test` runs the suite on both cores (pytest-xdist, `-n 2 --dist loadgroup`). A fixture
made once per module or session must then be made by one worker only: every test that uses
one is put in that fixture's group (`xdist_group`), and tests that share a fixture with
another group join it. The groups start first, since they are the long ones; the remaining
tests fill the gaps one by one.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile

import pytest

from graders.predict.runs import STORE_ENV
from tests import ROOT

__all__ = ["ROOT"]


@pytest.fixture(scope="session")
def kill_matrix() -> dict[str, object]:
    """{"ex3/wrong_swapped": VariantOutcome, ...}: every stored variant of ex3 and ex4, graded
    in one evaluator per exercise with the derandomized `ci` profile."""
    from graders.authoring.evidence import hypothesis_run
    from graders.authoring.variants import find_variants, grade_variants, outcome_of
    from graders.metadata import get_exercise
    outcomes = {}
    with hypothesis_run("ci"):
        for exercise_id in ("ex3", "ex4"):
            variants = find_variants(exercise_id)
            results = grade_variants(variants, get_exercise(exercise_id, ROOT))
            outcomes.update({f"{exercise_id}/{v.name}": outcome_of(v, r)
                             for v, r in zip(variants, results, strict=True)})
    return outcomes


QUICK_ENV = "Z2R_QUICK"
HEAVY = {"child": "starts a grading child (an evaluator process, sandboxed or not)",
         "training": "runs the reference program (a toy run, training, a rollout)",
         "browser": "drives chromium",
         "install": "builds, installs or runs the packaged wheel"}
GRADING_VERBS = {"check", "status", "grade-dir", "run", "autograder", "hint", "watch", "promote"}


def _needs(argv: object) -> str:
    """The mark a command needs in a quick run ('' for none)."""
    words = [str(a) for a in argv] if isinstance(argv, (list, tuple)) else str(argv).split()
    text = " ".join(words)
    if "diffusion.py" in text or "reference.figures" in text:
        return "training"
    if "chromium" in text:
        return "browser"
    for i, word in enumerate(words[:-1]):
        if word == "-m" and (words[i + 1] == "pytest" or words[i + 1] == "graders"
                             and GRADING_VERBS.intersection(words[i + 2:i + 3])):
            return "child"
    return ""


def _quick_guard() -> None:
    """In a quick run, starting what a deselected mark covers fails the test that does it."""
    from graders.evaluator.process import Evaluator

    def refuse(mark: str, what: str):
        pytest.fail(f"this test {what}: declare `pytest.mark.{mark}` (tests/conftest.py) so "
                    "that `make quick` leaves it to `make test`", pytrace=False)

    def start(self, *args, **kwargs):
        refuse("child", "starts a grading child")
    Evaluator.start = start
    popen = subprocess.Popen.__init__

    def guarded(self, args, *rest, **kwargs):
        if mark := _needs(args):
            refuse(mark, f"runs {' '.join(map(str, args))[:120]!r}")
        popen(self, args, *rest, **kwargs)
    subprocess.Popen.__init__ = guarded
    try:  # playwright starts chromium from its own driver process, not through Popen
        from playwright.sync_api import BrowserType
    except ImportError:
        return

    def launch(self, *args, **kwargs):
        refuse("browser", "launches chromium")
    BrowserType.launch = launch


def pytest_configure(config: pytest.Config) -> None:
    """The marks, the quick run's guard, and one store of reference runs for the session: made
    by the controller before the workers start, so they (and every process a test starts)
    inherit it."""
    for name, what in HEAVY.items():
        config.addinivalue_line("markers", f"{name}: {what} (make quick leaves it out)")
    if os.environ.get(QUICK_ENV):
        _quick_guard()
    if not hasattr(config, "workerinput"):
        config._z2r_store = tempfile.mkdtemp(prefix="z2r-run-store-")
        os.environ[STORE_ENV] = config._z2r_store


def pytest_unconfigure(config: pytest.Config) -> None:
    store = getattr(config, "_z2r_store", None)
    if store:
        shutil.rmtree(store, ignore_errors=True)


def _shared_fixtures(item: pytest.Item) -> list[str]:
    """The module- and session-scoped fixtures of this folder that `item` uses, as group keys
    (pytest's own, such as tmp_path_factory, are cheap and made by every worker)."""
    info = getattr(item, "_fixtureinfo", None)
    keys = []
    for name, defs in (info.name2fixturedefs.items() if info else ()):
        scope = defs[-1].scope
        if not getattr(defs[-1].func, "__module__", "").startswith("tests."):
            continue
        if scope == "session":
            keys.append(f"session:{name}")
        elif scope in ("module", "package"):
            keys.append(f"module:{item.nodeid.split('::')[0]}")
    return keys


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    parent: dict[str, str] = {}

    def find(key: str) -> str:
        while parent.setdefault(key, key) != key:
            key = parent[key]
        return key

    shared = {item.nodeid: _shared_fixtures(item) for item in items}
    for keys in shared.values():  # tests sharing two fixtures merge their groups
        for other in keys[1:]:
            parent[find(other)] = find(keys[0])
    for item in items:
        if shared[item.nodeid]:
            item.add_marker(pytest.mark.xdist_group(find(shared[item.nodeid][0])))
    items.sort(key=lambda item: not shared[item.nodeid])  # stable: groups first, in file order
