"""Hypothesis profiles, registered once for the project, chosen by HYPOTHESIS_PROFILE.

    learner   (default) few examples, fast: a learner's `pytest -k ex3` stays in its time
              budget.
    ci        more examples: what CI, batch grading and the promotion gate use.
    thorough  many more examples, random on every run, for an author validating a grader.

Grading with `learner` or `ci` is reproducible: each property is seeded from the exercise's
id, its metadata `version`, the property's key, the grading key and the graded file's own
bytes (`stable_seed`), so the same file gets the same examples, hence the same verdict, on
every run and machine, while a file cannot be fitted to the draws (a change to it draws new
ones, and graded runs use a key the learner does not hold). Nothing is written to
.hypothesis/ (database=None).

`activate_from_env()` (called by the root conftest) makes the chosen profile the default for
every Hypothesis test in the session. The graders themselves never rely on the global
default: `grading_settings()` derives their settings from the chosen profile, with the number
of examples per profile below and quiet output (the graders write their own feedback).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import os
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from hypothesis import HealthCheck, Phase, Verbosity, settings

ENV_VAR = "HYPOTHESIS_PROFILE"
DEFAULT_PROFILE = "learner"

# Every field that differs between profiles is set explicitly: a profile registered while
# another is loaded (HYPOTHESIS_PROFILE=ci in CI) would otherwise inherit from it.
settings.register_profile("learner", max_examples=100, derandomize=True, deadline=None,
                          database=None)
settings.register_profile("ci", max_examples=100, derandomize=True, database=None,
                          deadline=None, print_blob=True)
settings.register_profile("thorough", max_examples=2000, derandomize=False, deadline=None,
                          database=None)

# Examples per property when grading. The learner budget keeps `pytest -k ex3` at a few
# hundred milliseconds of grading on top of ~2 s of imports; ci is larger and reproducible.
# One count decides everywhere a grade is given (`pytest -k EX`, check, grade-dir, the
# autograder): learner and ci draw the same examples, so a file cannot pass under one and
# fail under the other; thorough is an author's search, never a grade.
GRADING_EXAMPLES = {"learner": 40, "ci": 40, "thorough": 1000}
T = TypeVar("T")
KEY_ENV = "Z2R_GRADING_KEY"     # the course's grading key; unset: the public one
PUBLIC_KEY = "public"


KEY_FILE = ".z2r-grading-key"   # the course's key, in the instructor's checkout (git-ignored)


def use_course_key(root: Path) -> str:
    """Grade with the course's key from now on (this process and the ones it starts): the key
    file in the course checkout `root`, made (random, 0600, atomically) the first time. It is
    git-ignored, so a learner's clone never holds it; the autograder bundle carries it.
    Returns the file's path as text, for the command to say."""
    path = Path(root) / KEY_FILE
    if not path.is_file():
        from reference.atomic import create_atomic
        with contextlib.suppress(FileExistsError):   # another grader made it first
            create_atomic(path, secrets.token_hex(32).encode("ascii") + b"\n")
        os.chmod(path, 0o600)
    key = path.read_text(encoding="ascii", errors="replace").strip()
    if len(key) < 32:
        raise ProfileError(f"{path}: the grading key is too short; delete it to make a new one")
    os.environ[KEY_ENV] = key
    return str(path)


def keeps_the_key(function: Callable[..., T]) -> Callable[..., T]:
    """`function` may call use_course_key, and the process's key variable is put back as it
    was when it returns or raises: a grading command run in-process (a test, a notebook)
    leaves nothing behind that would make the learner's own later checks draw the course's
    examples."""
    @functools.wraps(function)
    def kept(*args: Any, **kwargs: Any) -> T:
        before = os.environ.get(KEY_ENV)
        try:
            return function(*args, **kwargs)
        finally:
            if before is None:
                os.environ.pop(KEY_ENV, None)
            else:
                os.environ[KEY_ENV] = before
    return kept


def grading_key() -> str:
    """The key the graded examples are drawn from, with the file's own content: the course's
    (grade-dir and the autograder set it from the instructor's key file, which a learner's
    checkout does not hold) or, for a learner's own runs, the public one. A file fitted to the
    public key's draws meets other draws when it is graded."""
    return os.environ.get(KEY_ENV, "").strip() or PUBLIC_KEY


def _draw_only_from_the_strategies() -> None:
    """Hypothesis (from 6.131) also mixes in literal constants it finds in the source of the
    local modules loaded at the time of a draw, and caches them in .hypothesis/constants/ in
    the current directory. Which of the project's modules are loaded differs between
    `pytest -k ex3`, `python -m graders check` and the promotion gate, so the same file at the
    same seed could be given different cases, hence a different verdict (seen: ex4's
    wrong_prev_denominator failed `linear` at seed 2 only when forward_noise was not imported).
    The graders' cases come from their strategies and explicit examples alone. Hypothesis
    has no public switch for it (6.173: providers.py reads the loaded modules on every draw
    that may take a constant), so its private hook is replaced here, the harness's one use of
    a library's private name; test_profiles fails if the hook goes away."""
    from hypothesis.internal.conjecture import providers
    empty = providers.Constants()
    providers._get_local_constants = lambda: empty


_draw_only_from_the_strategies()


class ProfileError(RuntimeError):
    """HYPOTHESIS_PROFILE names a profile nobody registered (a broken environment)."""


def profile_name() -> str:
    """The profile chosen by HYPOTHESIS_PROFILE (default: learner); must be registered."""
    name = os.environ.get(ENV_VAR, "").strip() or DEFAULT_PROFILE
    try:
        settings.get_profile(name)
    except Exception as err:  # hypothesis raises InvalidArgument
        known = ", ".join(sorted(GRADING_EXAMPLES))
        raise ProfileError(f"{ENV_VAR}={name!r} is not a registered Hypothesis profile "
                           f"(the graders register: {known})") from err
    return name


def activate_from_env() -> str | None:
    """Load the profile HYPOTHESIS_PROFILE names, for the whole process; None when unset."""
    if not os.environ.get(ENV_VAR, "").strip():
        return None
    name = profile_name()
    settings.load_profile(name)
    return name


_SEEDS: list[int] = []   # the seeds of the enclosing seeded() blocks, innermost last


@contextlib.contextmanager
def seeded(seed: int | None) -> Iterator[None]:
    """Within the block, every graded property draws from `seed` too (the promotion gate
    grades each variant at several seeds); None: the usual draws."""
    if seed is None:
        yield
        return
    _SEEDS.append(int(seed))
    try:
        yield
    finally:
        _SEEDS.pop()


def stable_seed(key: str) -> int | None:
    """The seed of one graded property (`key` names the exercise version and the property),
    or None under a profile that draws fresh examples every run (thorough)."""
    if profile_name() == "thorough":
        return None
    if _SEEDS:
        key = f"{key}:seed={_SEEDS[-1]}"
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "little")


def grading_settings(share: float = 1.0) -> settings:
    """Settings for one graded property: `share` of the profile's examples, quiet, one bug per
    property, no deadline (learner code has its own time limit), no health checks (a slow
    learner function is graded on its answers, not rejected as a slow test)."""
    name = profile_name()
    examples = GRADING_EXAMPLES.get(name, GRADING_EXAMPLES[DEFAULT_PROFILE])
    return settings(
        settings.get_profile(name),
        max_examples=max(5, math.ceil(share * examples)),
        derandomize=False,   # seeded per property instead (stable_seed)
        verbosity=Verbosity.quiet,
        report_multiple_bugs=False,
        deadline=None,
        database=None,
        print_blob=False,
        suppress_health_check=list(HealthCheck),
        phases=(Phase.explicit, Phase.generate, Phase.shrink),
    )
