"""Evidence-gated promotion: `python -m graders promote EX [--dry-run] [--undo] [--seeds N]`.

An exercise moves from `exercises/suggested/` to `exercises/promoted/` only when every item of
its evidence holds: items 1-5 (graders/authoring/evidence.py) on the suggested file as it is,
item 6 (graders/authoring/page_check.py) on the promoted tree: a scratch overlay for
`--dry-run`, the real, staged tree otherwise. The move itself is one transaction
(graders/authoring/transaction.py): staged, checked, committed, or put back exactly. The file's
`PROMOTION` literal records the date and the evidence digest.
"""

from __future__ import annotations

import base64
import datetime as dt
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from graders.authoring.evidence import (
    DEFAULT_SEEDS,
    Evidence,
    check_seeds,
    identity,
    sha256_bytes,
)
from graders.authoring.evidence_code import code_evidence
from graders.authoring.evidence_predict import predict_evidence, predict_seeds
from graders.authoring.page_check import overlay, page_item
from graders.authoring.transaction import (
    JOURNAL,
    Move,
    PromoteError,
    apply_move,
    commit_message,
    head,
    in_git_checkout,
    index_entry,
    journal_path,
    recover,
)
from graders.metadata import ROOT, Exercise, ExerciseNotFound, MetadataError, get_exercise
from graders.metadata.files import read_literal, read_regular, set_literal

__all__ = ["JOURNAL", "PromoteError", "promote", "recover", "undo"]

Say = Callable[[str], None]


# ---- the commands ----------------------------------------------------------------------------

def gather_evidence(exercise: Exercise, root: Path, seeds: int | None = None) -> Evidence:
    """Items 1-5 of the gate (evidence_code.py, evidence_predict.py) on the exercise file as
    it is (changes nothing in the tree)."""
    count = seeds if seeds is not None else DEFAULT_SEEDS[exercise.kind]
    check_seeds(count)
    source = read_regular(exercise.path)  # RefusedFile (an OSError): not a regular file
    ident = identity(root, exercise.id)
    with tempfile.TemporaryDirectory(prefix="z2r-promote-") as tmp:
        if exercise.kind == "predict":
            seed_list = predict_seeds(exercise, count)
            items = predict_evidence(exercise, seed_list, Path(tmp))
        else:
            seed_list = list(range(1, count + 1))
            items = code_evidence(exercise, root, seed_list)
    return Evidence(exercise, exercise.relpath(root), sha256_bytes(source), ident, seed_list,
                    items)

def _with_record(path: Path, record: Any) -> bytes:
    """The file's bytes with its PROMOTION literal set to `record` (the file is not touched)."""
    with tempfile.TemporaryDirectory(prefix="z2r-record-") as tmp:
        copy = Path(tmp) / path.name
        copy.write_bytes(path.read_bytes())
        set_literal(copy, "PROMOTION", record)
        return copy.read_bytes()


def _prepare(exercise_id: str, root: Path, op: str) -> tuple[Exercise, Move]:
    missing = [rel for rel in ("chapter/chapter.toml", "site_render/__main__.py",
                               "graders/metadata/__init__.py") if not (root / rel).is_file()]
    if missing:
        raise PromoteError(f"{root} is not a checkout of the harness (it lacks "
                           f"{', '.join(missing)}): promotion checks the page too")
    try:
        exercise = get_exercise(exercise_id, root)
    except (ExerciseNotFound, MetadataError) as err:
        raise PromoteError(str(err)) from None
    want, to = ("suggested", "promoted") if op == "promote" else ("promoted", "suggested")
    if exercise.status != want:
        hint = (f"to return it: python -m graders promote --undo {exercise.id}" if op == "promote"
                else f"to promote it: python -m graders promote {exercise.id}")
        raise PromoteError(f"{exercise.id} is {exercise.status} ({exercise.relpath(root)}), not "
                           f"{want}; {hint}")
    src = exercise.relpath(root)
    dest = f"exercises/{to}/{exercise.path.name}"
    if (root / dest).exists():
        raise PromoteError(f"{dest} already exists: remove or rename it first")
    git = in_git_checkout(root)
    index = None
    if git:
        index = index_entry(root, src)
        if index_entry(root, dest) is not None:
            raise PromoteError(f"{dest} is in the git index: unstage it first")
    move = Move(op, exercise.id, src, dest, base64.b64encode(exercise.path.read_bytes()).decode(),
                exercise.path.stat().st_mode & 0o7777, index, head(root) if git else None,
                not (root / dest).parent.is_dir(), git)
    return exercise, move


def _recover_or_refuse(root: Path, dry_run: bool, say: Say) -> None:
    if not journal_path(root).exists():
        return
    if dry_run:
        raise PromoteError(f"{JOURNAL} is there: an earlier promotion was cut short. Run the "
                           "command without --dry-run; it puts the tree back first")
    recover(root, say)


def promote(exercise_id: str, root: Path = ROOT, *, dry_run: bool = False,
            seeds: int | None = None, say: Say = print) -> int:
    """The gate, then the move. 0 promoted (or, dry run, would be), 1 refused.
    PromoteError for bad usage; KeyboardInterrupt after the tree was put back."""
    root = Path(root).resolve()
    if seeds is not None:
        check_seeds(seeds)
    _recover_or_refuse(root, dry_run, say)
    exercise, move = _prepare(exercise_id, root, "promote")
    say(f"Gathering the evidence for {exercise.id} (grading, variants, seeds: this takes a "
        "while) ...")
    evidence = gather_evidence(exercise, root, seeds)
    today = dt.datetime.now(dt.UTC)
    record = {"date": today.strftime("%Y-%m-%d"), "evidence_sha256": evidence.digest(),
              "source_sha256": evidence.source_sha256, "seeds": evidence.seeds,
              "checked": [i.key for i in evidence.items]}
    content = _with_record(exercise.path, record)
    if dry_run or not evidence.ok:
        with tempfile.TemporaryDirectory(prefix="z2r-overlay-") as tmp:
            tree = overlay(root, Path(tmp), move.src, move.dest, content)
            evidence.items.append(page_item(tree, exercise.id, move.dest, "promoted"))
        say(evidence.report())
        if dry_run:
            verdict = "every item holds" if evidence.ok else \
                f"{len(evidence.failed)} item(s) fail"
            say(f"\nDry run: {verdict}; nothing was changed.")
        else:
            say(f"\nNot promoted: {len(evidence.failed)} item(s) fail (see 'what to do'); the "
                "tree is unchanged.")
        return 0 if evidence.ok else 1

    message = commit_message(move, exercise.title, evidence.report() + "\n6. page builds, "
                              "site_render check and pytest collection: passed on the staged "
                              "tree before this commit")
    item, sha = apply_move(root, move, content,
                           lambda: page_item(root, exercise.id, move.dest, "promoted"), message)
    evidence.items.append(item)
    say(evidence.report())
    if not item.ok:
        say("\nNot promoted: the page check failed on the staged tree; everything was put back.")
        return 1
    where = f"committed {sha[:10]}" if sha else "not a git checkout: files moved"
    say(f"\nPromoted: {move.src} -> {move.dest} ({where}); PROMOTION records the date and the "
        f"evidence digest. Undo with: python -m graders promote --undo {exercise.id}")
    return 0


def undo(exercise_id: str, root: Path = ROOT, *, dry_run: bool = False, say: Say = print) -> int:
    """Return a promoted exercise to suggested/ (PROMOTION back to None), page checked."""
    root = Path(root).resolve()
    _recover_or_refuse(root, dry_run, say)
    exercise, move = _prepare(exercise_id, root, "undo")
    content = _with_record(exercise.path, None)
    previous = read_literal(exercise.path, "PROMOTION")
    if dry_run:
        with tempfile.TemporaryDirectory(prefix="z2r-overlay-") as tmp:
            tree = overlay(root, Path(tmp), move.src, move.dest, content)
            item = page_item(tree, exercise.id, move.dest, "suggested", number=1)
        say("\n".join(item.lines()))
        say(f"\nDry run: {exercise.id} {'can' if item.ok else 'cannot'} return to "
            f"{move.dest}; nothing was changed.")
        return 0 if item.ok else 1
    body = f"Its promotion record was: {previous!r}"
    item, sha = apply_move(root, move, content,
                           lambda: page_item(root, exercise.id, move.dest, "suggested", 1),
                           commit_message(move, exercise.title, body))
    say("\n".join(item.lines()))
    if not item.ok:
        say(f"\n{exercise.id} stays promoted: the page check failed; everything was put back.")
        return 1
    where = f"committed {sha[:10]}" if sha else "files moved"
    say(f"\nReturned {exercise.id} to suggested: {move.src} -> {move.dest} ({where}).")
    return 0
