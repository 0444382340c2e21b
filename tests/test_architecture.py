"""The import arrows ARCHITECTURE.md forbids, enforced on every Python file of the project.

Read from the source (every `import`, lazy ones inside functions included), so an arrow added
anywhere fails here with the file and line. That a real page build and check load no torch is
tests/test_site_page.py's test_build_and_check_import_neither_torch_nor_the_program.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("reference", "graders", "site_render", "exercises", "tests", "bench")
# reference/ but its stdlib-only atomic writer
PROGRAM = ("reference.diffusion", "reference.plumbing", "reference.pusht", "reference.figures")

# (files, the imports they must never make, why) — the table in ARCHITECTURE.md.
FORBIDDEN = (
    ("exercises/", OURS, "a learner's file imports nothing of the harness"),
    ("reference/", ("graders", "site_render.build", "site_render.check", "site_render.claims",
                    "tests", "bench", "exercises"), "the reference is the bottom layer"),
    ("site_render/", ("torch", *PROGRAM, "graders", "tests", "bench"),
     "the page reads files; it never imports torch or the program"),
    ("graders/evaluator/child.py", ("graders", "site_render", "tests", "bench", "exercises"),
     "the sandboxed child sees its own folder and reference/ only"),
    ("graders/evaluator/wire.py", OURS, "the frames are shared by both sides of the boundary"),
    ("graders/metadata.py", ("graders", "site_render", "torch", *PROGRAM),
     "stdlib (and reference.atomic) only: the page loads it from its file"),
    ("graders/results.py", ("graders", "site_render", "torch", *PROGRAM),
     "stdlib (and reference.atomic) only: scores and Gradescope JSON"),
    ("reference/atomic.py", OURS + ("torch",), "stdlib only: everyone's atomic writer"),
    ("graders/", ("tests", "bench", "exercises"), "the graders never import what they grade"),
)


def _python_files() -> list[Path]:
    skip = {".venv", "outputs", "build", ".git", "__pycache__"}
    return sorted(p for p in ROOT.rglob("*.py")
                  if not skip & set(p.relative_to(ROOT).parts))


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_bytes(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]
    return found


def _matches(name: str, banned: str) -> bool:
    return name == banned or name.startswith(banned + ".")


def arrow_violations(root: Path = ROOT) -> list[str]:
    problems = []
    for path in _python_files():
        rel = path.relative_to(root).as_posix()
        rules = [(banned, why) for where, banned, why in FORBIDDEN
                 if rel == where or (where.endswith("/") and rel.startswith(where))]
        if not rules:
            continue
        for line, name in _imports(path):
            for banned, why in rules:
                hit = next((b for b in banned if _matches(name, b)), None)
                if hit:
                    problems.append(f"{rel}:{line}: imports {name} ({why})")
    return sorted(set(problems))


def test_no_forbidden_import_arrow_exists():
    assert arrow_violations() == []


def test_the_checker_sees_a_forbidden_arrow(tmp_path, monkeypatch):
    """The scan is not vacuous: a lazy `import torch` inside a site_render function is found."""
    bad = ROOT / "site_render" / "_arrow_probe.py"
    bad.write_text("def draw():\n    import torch\n    return torch\n")
    try:
        assert arrow_violations() == ["site_render/_arrow_probe.py:2: imports torch (the page "
                                      "reads files; it never imports torch or the program)"]
    finally:
        bad.unlink()
