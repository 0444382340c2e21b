"""Where the harness comes from when it grades a class: the instructor's course checkout (the
one the running graders belong to, `graders.metadata.harness_root`), never the folder being
graded. `class_folder_problem` says why a class folder cannot be graded from here: when it is
or holds that checkout (the checkout would be graded as a submission, and a submission sitting
beside the harness's own files could stand in for them), when it lies inside one of the
checkout's own folders, or when it is on Python's import path (a submission's `graders/`,
`torch.py` or `reference/` would then be imported in place of the real ones, unsandboxed).
"""

from __future__ import annotations

import sys
from pathlib import Path

from graders.metadata import CODE_ROOT

# the checkout's folders whose files are the harness or what it grades with
HARNESS_FOLDERS = ("graders", "reference", "exercises", "chapter", "site_render")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def class_folder_problem(directory: Path, root: Path) -> str:
    """'' when `directory` can be graded with the harness at `root`, else one line saying
    why not and what to do."""
    folder = Path(directory).resolve()
    roots = {Path(root).resolve(), CODE_ROOT}
    for checkout in sorted(roots):
        if _inside(checkout, folder):
            what = "is" if checkout == folder else "holds"
            return (f"{directory} {what} the course checkout the graders run from "
                    f"({checkout}); a class folder must be a folder of its own, outside it: "
                    "move the submissions elsewhere and grade that folder")
        for name in HARNESS_FOLDERS:
            if _inside(folder, checkout / name):
                return (f"{directory} is inside the harness's own {name}/ folder "
                        f"({checkout / name}); move the submissions out of the course "
                        "checkout and grade them there")
    for entry in sys.path:
        try:
            place = Path(entry or ".").resolve()
            exists = place.exists()   # not a path hook's name (an editable install's)
        except OSError:
            continue
        if exists and _inside(place, folder):
            return (f"{directory} holds {place}, a folder Python imports modules from, so a "
                    "submission's files could be imported in place of the harness's own; "
                    "run grade-dir from outside the class folder (cd elsewhere)")
    return ""
