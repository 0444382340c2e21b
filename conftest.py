"""Repository-root pytest configuration.

`pytest -k ex3` at the root collects the exercise files (testpaths = ["exercises"] in
pyproject.toml) as one graded item each: see graders/pytest_plugin.py. `pytest tests` (the
project's own suite, `make test`) collects nothing from exercises/. Both load the Hypothesis
profile named by HYPOTHESIS_PROFILE (graders/profiles.py; CI exports HYPOTHESIS_PROFILE=ci).
"""

from graders.pytest_plugin import (  # noqa: F401  (pytest finds hooks by name)
    pytest_collect_file,
    pytest_collection_modifyitems,
    pytest_configure,
    pytest_sessionfinish,
    pytest_terminal_summary,
    pytest_unconfigure,
)
