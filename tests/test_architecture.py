"""The import arrows ARCHITECTURE.md forbids, enforced on every Python file of the project.

Read from the source (every `import`, lazy ones inside functions included), so an arrow added
anywhere fails here with the file and line. That a real page build and check load no torch is
tests/site_render/test_page.py's test_build_and_check_import_neither_torch_nor_the_program.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests import ROOT

OURS = ("reference", "graders", "site_render", "exercises", "tests", "bench")
# reference/ but its stdlib-only atomic writer
PROGRAM = ("reference.diffusion", "reference.plumbing", "reference.pusht", "reference.figures")

# (files, the imports they must never make, why[, files the rule leaves out]) — the table in
# ARCHITECTURE.md.
FORBIDDEN = (
    ("exercises/suggested/", OURS, "a learner's file imports nothing of the harness"),
    ("exercises/promoted/", OURS, "a learner's file imports nothing of the harness"),
    ("exercises/solutions/", ("graders", "site_render", "tests", "bench"),
     "stored implementations are graded like a learner's file (the reference is allowed)"),
    ("reference/", ("graders", "site_render.build", "site_render.check", "site_render.claims",
                    "tests", "bench", "exercises"), "the reference is the bottom layer"),
    ("site_render/", ("torch", *PROGRAM, "graders", "tests", "bench"),
     "the page reads files; it never imports torch or the program"),
    ("graders/evaluator/child.py", ("graders", "site_render", "tests", "bench", "exercises"),
     "the sandboxed child sees its own folder and reference/ only"),
    ("graders/evaluator/wire.py", OURS, "the frames are shared by both sides of the boundary"),
    ("graders/metadata/", ("graders", "site_render", "torch", *PROGRAM),
     "stdlib (and reference.atomic) only: the page loads it from its file"),
    ("graders/results.py", ("graders", "site_render", "torch", *PROGRAM),
     "stdlib (and reference.atomic) only: scores and Gradescope JSON"),
    ("reference/atomic.py", OURS + ("torch",), "stdlib only: everyone's atomic writer"),
    ("graders/", ("tests", "bench", "exercises"), "the graders never import what they grade"),
    ("graders/", ("graders.authoring",), "the grading runtime never imports authoring",
     ("graders/authoring/", "graders/cli_instructor.py")),
)


def _covers(where: str, rel: str) -> bool:
    return rel == where or (where.endswith("/") and rel.startswith(where))


def _python_files(root: Path) -> list[Path]:
    skip = {".venv", "outputs", "build", ".git", "__pycache__"}
    return sorted(p for p in root.rglob("*.py")
                  if not skip & set(p.relative_to(root).parts))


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
    for path in _python_files(root):
        rel = path.relative_to(root).as_posix()
        rules = [(banned, why) for where, banned, why, *left_out in FORBIDDEN
                 if _covers(where, rel)
                 and not any(_covers(u, rel) for u in (left_out[0] if left_out else ()))]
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


def test_the_checker_sees_a_forbidden_arrow(tmp_path):
    """The scan is not vacuous: a lazy `import torch` inside a site_render function is found
    (in a tree of its own: the checkout is never written, other tests read it meanwhile)."""
    (tmp_path / "site_render").mkdir()
    (tmp_path / "site_render" / "probe.py").write_text("def draw():\n    import torch\n"
                                                       "    return torch\n")
    (tmp_path / "reference").mkdir()
    (tmp_path / "reference" / "fine.py").write_text("import torch\n")
    assert arrow_violations(tmp_path) == ["site_render/probe.py:2: imports torch (the page "
                                          "reads files; it never imports torch or the program)"]


def test_the_runtime_may_not_import_authoring_but_authoring_may_import_the_runtime(tmp_path):
    """The one arrow between graders/ and graders/authoring/: a runtime module that reaches
    into authoring (even lazily) is named; authoring using the runtime, and the instructor's
    command table dispatching to authoring, are not."""
    lazy = "def f():\n    import graders.authoring.draft\n"
    for rel, text in (("graders/instructor/batch.py", lazy),
                      ("graders/authoring/promote.py", "from graders.grading import grade\n"),
                      ("graders/cli_instructor.py", "from graders.authoring import promote\n")):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert arrow_violations(tmp_path) == [
        "graders/instructor/batch.py:2: imports graders.authoring.draft (the grading runtime "
        "never imports authoring)"]


# ---- import cycles among the graders' modules ---------------------------------------------

# Cycles left to untangle (issue 30; none is left now); a new one fails the test, and so does
# one that is gone but still listed here.
KNOWN_CYCLES: set[tuple[str, ...]] = set()


def import_cycles(root: Path = ROOT, package: str = "graders") -> set[tuple[str, ...]]:
    """The groups of the package's modules that import each other in a circle (every import,
    lazy ones included), each as a sorted tuple of module names."""
    modules = {}
    for path in _python_files(root / package):
        name = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = path
    graph = {m: {n for _, n in _imports(p) if n in modules and n != m}
             for m, p in modules.items()}
    reach = {m: set() for m in graph}
    for start in graph:   # small graph: a search from each module
        todo = list(graph[start])
        while todo:
            m = todo.pop()
            if m not in reach[start]:
                reach[start].add(m)
                todo += graph[m]
    return {tuple(sorted({m} | {n for n in reach[m] if m in reach[n]}))
            for m in graph if m in reach[m]}


def test_no_new_import_cycle_and_the_evidence_circle_is_gone():
    cycles = import_cycles()
    assert cycles == KNOWN_CYCLES, (cycles - KNOWN_CYCLES, KNOWN_CYCLES - cycles)
    assert not any(m.startswith("graders.authoring.evidence") for c in cycles for m in c)


def test_the_cycle_check_sees_a_circle(tmp_path):
    (tmp_path / "graders").mkdir()
    (tmp_path / "graders" / "a.py").write_text("def f():\n    from graders.b import g\n")
    (tmp_path / "graders" / "b.py").write_text("from graders.a import f\n")
    (tmp_path / "graders" / "c.py").write_text("from graders.a import f\n")
    assert import_cycles(tmp_path) == {("graders.a", "graders.b")}


# ---- adding an exercise touches its own files only (ARCHITECTURE.md, "Adding an exercise") -----
THROWAWAY = '''"""A throwaway bug hunt: the noise term has the wrong sign."""

import torch

EXERCISE = {
    "id": "ex5",
    "title": "Bug hunt: a sign",
    "kind": "bughunt",
    "points": 2,
    "function": "forward_noise",
    "grader": "graders.properties.forward_noise",
    "prompt": "One sign in `forward_noise` is wrong. Find it.",
    "hint": "Noise is added, not taken away.",
}

PROMOTION = None


def forward_noise(x0: torch.Tensor, noise: torch.Tensor, acp) -> torch.Tensor:
    return acp ** 0.5 * x0 - (1 - acp) ** 0.5 * noise
'''


def _variant(expect: str, kind: str, summary: str, body: str, killed_by: str = "") -> str:
    killed = f', "killed_by": [{killed_by!r}]' if killed_by else ""
    return (f'VARIANT = {{"expect": {expect!r}, "kind": {kind!r}, "summary": {summary!r}'
            f'{killed}}}\n\n\ndef forward_noise(x0, noise, acp):\n    return {body}\n')


@pytest.mark.child
def test_adding_an_exercise_touches_only_its_own_files(tmp_path):
    """The documented steps, followed once: the exercise file and its solutions folder are
    the only new files; discovery, status, `pytest -k`, grading, the kill matrix and the page
    all find the exercise from its metadata."""
    import shutil
    tree = tmp_path / "repo"
    for name in ("graders", "exercises", "reference", "site_render", "chapter"):
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("conftest.py", "pyproject.toml"):
        shutil.copy(ROOT / name, tree / name)
    before = {p.relative_to(tree) for p in tree.rglob("*") if p.is_file()}

    # 1. the exercise file; 2. its solution and variants beside the exercises
    (tree / "exercises/suggested/ex5_bughunt_sign.py").write_text(THROWAWAY)
    solutions = tree / "exercises/solutions/ex5"
    solutions.mkdir()
    right = "acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise"
    (solutions / "solution.py").write_text(_variant("pass", "solution", "the fix", right))
    (solutions / "correct_sqrt.py").write_text(_variant(
        "pass", "correct", "torch.sqrt", "acp ** 0.5 * x0 + (1 - acp) ** 0.5 * noise * 1.0"))
    (solutions / "wrong_shipped.py").write_text(_variant(
        "fail", "wrong", "the shipped sign", "acp ** 0.5 * x0 - (1 - acp) ** 0.5 * noise",
        "agrees_with_reference"))
    # 3. its grader: forward_noise's SUITE already grades this function (EXERCISE["grader"])
    added = {p.relative_to(tree) for p in tree.rglob("*") if p.is_file()} - before
    assert all(p.parts[0] == "exercises" for p in added), added

    env = {**os.environ, "HYPOTHESIS_PROFILE": "ci", "PYTHONDONTWRITEBYTECODE": "1"}

    commands = {
        "status": ["-m", "graders", "status"],
        "collected": ["-m", "pytest", "--collect-only", "-q", "-k", "ex5"],
        "stub": ["-m", "graders", "check", "ex5"],
        "fixed": ["-m", "graders", "check", "ex5", "--impl",
                  "exercises/solutions/ex5/solution.py"],
        "matrix": ["-m", "graders.authoring.variants", "ex5"],
        "page": ["-m", "site_render", "build", "--out", str(tmp_path / "site")],
    }
    procs = {name: subprocess.Popen([sys.executable, *cmd], cwd=tree, env=env, text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for name, cmd in commands.items()}  # at once: six torch imports overlap
    out = {name: (proc.communicate(timeout=600)[0], proc.returncode)
           for name, proc in procs.items()}
    assert "ex5" in out["status"][0], out["status"]
    assert "exercises/suggested/ex5_bughunt_sign.py::ex5" in out["collected"][0], out["collected"]
    assert out["stub"][1] == 1, out["stub"]
    assert out["fixed"][1] == 0, out["fixed"]
    assert out["matrix"][1] == 0, out["matrix"]
    assert out["page"][1] == 0, out["page"]
    html = (tmp_path / "site" / "index.html").read_text(encoding="utf-8")
    assert html.index('id="exercise-ex4"') < html.index('id="exercise-ex5"')
