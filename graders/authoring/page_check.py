"""Evidence item 6: the page builds, `site_render check` passes and `pytest -k EX` collects the
exercise, on a tree where it has moved (a scratch overlay for a dry run, the staged tree for the
real move)."""

from __future__ import annotations

import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from graders.authoring.evidence import Item
from graders.authoring.transaction import run_interruptibly

PAGE_TIMEOUT_S = 300.0


def _clip(text: str, width: int) -> str:
    return text if len(text) <= width else text[:width - 1] + "…"


def _build(item: Item, tree: Path, exercise_id: str, status: str, env: dict) -> None:
    with tempfile.TemporaryDirectory(prefix="z2r-page-") as out:
        built = run_interruptibly([sys.executable, "-m", "site_render", "--root", str(tree),
                                   "build", "--out", out], cwd=tree, env=env,
                                  timeout=PAGE_TIMEOUT_S)
        html_path = Path(out) / "index.html"
        if built.returncode != 0 or not html_path.is_file():
            item.problem(f"the page does not build: {built.stderr.strip()[-800:]}",
                         f"site_render build: exit {built.returncode}")
            return
        html = html_path.read_text(encoding="utf-8")
    tag = re.search(rf'<article\b[^>]*\bid="exercise-{re.escape(exercise_id)}"[^>]*>', html)
    shown = re.search(r'class="([^"]*)"', tag.group(0)).group(1).split() if tag else []
    item.saw(f"site_render build: ok, {exercise_id} shown as "
             f"{status if status in shown else 'missing or ' + ' '.join(shown)}")
    if status not in shown:
        item.problem(f"the page does not show {exercise_id} as {status}: check "
                     "chapter/chapter.toml [exercises] order and the exercise reader")
    warnings = [w for w in built.stderr.splitlines() if w.startswith("warning:")]
    if warnings:
        item.saw(f"build: {len(warnings)} drift warning(s) in the page banner")


def _drift(item: Item, tree: Path, env: dict) -> None:
    checked = run_interruptibly([sys.executable, "-m", "site_render", "--root", str(tree),
                                 "check"], cwd=tree, env=env, timeout=PAGE_TIMEOUT_S)
    item.saw(f"site_render check: exit {checked.returncode}")
    if checked.returncode == 0:
        return
    problems = [p for p in checked.stderr.strip().splitlines()
                if not p.startswith("site_render check:")]
    item.saw(*[f"  {_clip(p, 160)}" for p in problems[:4]])
    if len(problems) > 4:
        item.saw(f"  ... and {len(problems) - 4} more")
    item.problem(f"fix the drift site_render check reports ({len(problems)} problem(s); "
                 "python -m site_render check lists them all), then promote again")


def _collected(item: Item, tree: Path, exercise_id: str, rel: str, env: dict) -> None:
    collected = run_interruptibly([sys.executable, "-m", "pytest", "--collect-only", "-q", "-k",
                                   exercise_id], cwd=tree, env=env, timeout=PAGE_TIMEOUT_S)
    nodes = [line.strip() for line in collected.stdout.splitlines() if "::" in line]
    want = f"{rel}::{exercise_id}"
    item.saw(f"pytest -k {exercise_id} collects: {', '.join(nodes) or 'nothing'}")
    if nodes != [want]:
        item.problem(f"pytest -k {exercise_id} must collect exactly {want}: "
                     f"{collected.stdout.strip()[-400:] or collected.stderr.strip()[-400:]}")


def page_item(tree: Path, exercise_id: str, rel: str, status: str, number: int = 6) -> Item:
    """Build the page and run the drift checks on `tree`, where the exercise file is `rel`;
    the page must show the exercise with `status`, and `pytest -k EX` must collect it there."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    item = Item(number, "page", f"page builds, site_render check passes, learners reach {rel}")
    start = time.perf_counter()
    _build(item, tree, exercise_id, status, env)
    _drift(item, tree, env)
    _collected(item, tree, exercise_id, rel, env)
    item.seconds = time.perf_counter() - start
    return item


def overlay(root: Path, tmp: Path, src_rel: str, dest_rel: str, content: bytes) -> Path:
    """A scratch tree that is `root` with one exercise moved: every top-level entry but
    exercises/ is a symlink to the real one, exercises/ is a copy with the move applied."""
    tree = tmp / "tree"
    tree.mkdir()
    for entry in root.iterdir():
        if entry.name not in ("exercises", ".git"):
            (tree / entry.name).symlink_to(entry)
    shutil.copytree(root / "exercises", tree / "exercises",
                    ignore=shutil.ignore_patterns("__pycache__", ".promotion-journal.json*"))
    (tree / src_rel).unlink()
    (tree / dest_rel).parent.mkdir(parents=True, exist_ok=True)
    (tree / dest_rel).write_bytes(content)
    return tree
