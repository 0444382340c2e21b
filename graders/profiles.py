"""Hypothesis profiles, registered once for the project, chosen by HYPOTHESIS_PROFILE.

    learner   (default) random examples, fast: a learner's `pytest -k ex3` stays in its time
              budget; each run draws new examples, so a lucky hard-coded answer does not last.
    ci        derandomize=True and database=None: the same examples on every machine and every
              run, nothing written to .hypothesis/; `.ci/run` exports HYPOTHESIS_PROFILE=ci.
    thorough  many more examples, for an instructor validating a grader or a variant.

`activate_from_env()` (called by the root conftest) makes the chosen profile the default for
every Hypothesis test in the session. The graders themselves never rely on the global
default: `grading_settings()` derives their settings from the chosen profile, with the number
of examples per profile below and quiet output (the graders write their own feedback).
"""

from __future__ import annotations

import math
import os

from hypothesis import HealthCheck, Phase, Verbosity, settings

ENV_VAR = "HYPOTHESIS_PROFILE"
DEFAULT_PROFILE = "learner"

# Every field that differs between profiles is set explicitly: a profile registered while
# another is loaded (HYPOTHESIS_PROFILE=ci in CI) would otherwise inherit from it.
settings.register_profile("learner", max_examples=100, derandomize=False, deadline=None,
                          database=None)
settings.register_profile("ci", max_examples=100, derandomize=True, database=None,
                          deadline=None, print_blob=True)
settings.register_profile("thorough", max_examples=2000, derandomize=False, deadline=None,
                          database=None)

# Examples per property when grading. The learner budget keeps `pytest -k ex3` at a few
# hundred milliseconds of grading on top of ~2 s of imports; ci is larger and reproducible.
GRADING_EXAMPLES = {"learner": 20, "ci": 60, "thorough": 1000}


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


def grading_settings(share: float = 1.0) -> settings:
    """Settings for one graded property: `share` of the profile's examples, quiet, one bug per
    property, no deadline (learner code has its own time limit), no health checks (a slow
    learner function is graded on its answers, not rejected as a slow test)."""
    name = profile_name()
    examples = GRADING_EXAMPLES.get(name, GRADING_EXAMPLES[DEFAULT_PROFILE])
    return settings(
        settings.get_profile(name),
        max_examples=max(5, math.ceil(share * examples)),
        verbosity=Verbosity.quiet,
        report_multiple_bugs=False,
        deadline=None,
        database=None,
        print_blob=False,
        suppress_health_check=list(HealthCheck),
        phases=(Phase.explicit, Phase.generate, Phase.shrink),
    )
