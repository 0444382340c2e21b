"""The files the harness writes from templates (jinja2): the Gradescope bundle's scripts
(graders/authoring/templates/) and the generator's exercise files
(graders/authoring/draft/templates/).

A value the template names and the caller does not give is an error (StrictUndefined), never
an empty string in a generated script. jinja2 is imported on first use: the autograder image
grades without it.
"""

from __future__ import annotations

from pathlib import Path


def render(template: Path, **values: object) -> str:
    """The text of `template` (a .j2 file) with `values` filled in, its last newline kept."""
    import jinja2
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(template.parent),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             autoescape=False)
    return env.get_template(template.name).render(**values)
