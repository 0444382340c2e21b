"""An exercise file read without running it: its bytes through `read_regular` (the one way the
trusted side reads a file anyone else controls), its top-level literals (`read_literals`: a
half-edited function below them never stops the read), the fingerprint of its code, and a
literal rewritten in place (`set_literal`).

Standard library only (and reference.atomic to rewrite), like the rest of this package: the
page renderer loads it from its files.
"""

from __future__ import annotations

import ast
import errno
import hashlib
import io
import os
import pprint
import re
import stat
import tokenize
from collections.abc import Iterable
from pathlib import Path
from typing import Any


class MetadataError(ValueError):
    """An exercise file whose metadata cannot be used (names the file and, when known, line)."""



LITERALS = ("EXERCISE", "PROMOTION", "DRAFT")   # the metadata a tool reads from an exercise file
FINGERPRINT = re.compile(r"[0-9a-f]{64}")


def code_fingerprint(source: str, answers: Iterable[str] = ()) -> str | None:
    """sha256 of a file's code as Python reads it: its syntax tree without docstrings and
    without the top-level assignments to the metadata literals (EXERCISE, PROMOTION, DRAFT)
    and to `answers` (the variable of a written answer), so that comments, layout, docstrings,
    metadata and answers do not count, and any other change does. None when the source does
    not parse."""
    skipped = {*LITERALS, *answers}
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None
    tree.body = [node for node in tree.body if assignment(node)[0] not in skipped]
    try:
        for node in list(ast.walk(tree)):
            body = getattr(node, "body", None)
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                    and body and isinstance(body[0], ast.Expr) \
                    and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
        text = ast.dump(tree, include_attributes=False)
    except RecursionError:
        return None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


SOURCE_LIMIT = 1_000_000    # bytes: the most of one file the harness reads (an exercise is ~20 kB)


class RefusedFile(OSError):
    """A file the harness does not read: a symbolic link (on the way or at the end), not a
    regular file (a FIFO, a device, a folder), larger than the limit, or unreadable. Its text
    says why, without the path (the caller names the file as its reader knows it)."""


def read_regular(path: str | os.PathLike, limit: int = SOURCE_LIMIT, *,
                 base: str | os.PathLike | None = None) -> bytes:
    """The bytes of a regular file, read once, at most `limit` of them, never blocking and
    never through a symbolic link: the one way the trusted side reads a file a submission
    (or any author) controls. With `base`, `path` is relative to it and every folder on the
    way is opened without following a link too, so swapping one for a link between a check
    and this read changes nothing. Raises RefusedFile."""
    flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    parts = Path(path).parts if base is not None else ()
    if base is not None and (not parts or Path(path).is_absolute() or ".." in parts):
        raise RefusedFile(f"{path} is not a path inside its folder")
    folder = None
    try:
        if base is not None:
            folder = os.open(base, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
            for i, part in enumerate(parts[:-1]):
                try:
                    inner = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW
                                    | os.O_CLOEXEC, dir_fd=folder)
                except OSError as err:
                    shown = "/".join(parts[:i + 1])
                    if err.errno in (errno.ELOOP, errno.ENOTDIR) and os.path.islink(
                            os.path.join(base, *parts[:i + 1])):
                        raise RefusedFile(f"{shown} is a symbolic link; submit the files "
                                          "themselves") from None
                    raise RefusedFile(f"{shown} cannot be opened ({err.strerror})") from None
                os.close(folder)
                folder = inner
        try:
            fd = os.open(parts[-1] if base is not None else path, flags, dir_fd=folder)
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise RefusedFile("is a symbolic link; submit the file itself") from None
            raise RefusedFile(f"cannot be read ({err.strerror})") from None
    finally:
        if folder is not None:
            os.close(folder)
    try:
        info = os.fstat(fd)  # the opened file itself, whatever the name points at by now
        if not stat.S_ISREG(info.st_mode):
            raise RefusedFile("is not a regular file")
        if info.st_size > limit:
            raise RefusedFile(f"is {info.st_size:,} bytes (more than the {limit:,} allowed)")
        chunks, total = [], 0
        while True:  # a file that grows while it is read stops at limit + 1 bytes
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise RefusedFile(f"grew past the {limit:,} bytes allowed while it was read")
        return b"".join(chunks)
    except OSError as err:
        if isinstance(err, RefusedFile):
            raise
        raise RefusedFile(f"cannot be read ({err.strerror})") from None
    finally:
        os.close(fd)


def decode_source(data: bytes, where: str = "<source>") -> str:
    """A file's bytes as Python decodes a source file (a BOM or a coding line is honoured);
    MetadataError when they are not text."""
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
        return data.decode(encoding)
    except (UnicodeDecodeError, SyntaxError, LookupError) as err:
        raise MetadataError(f"{where}: cannot be read ({err})") from err


def read_literals(path: Path, names: Iterable[str]) -> dict[str, tuple[Any, int]]:
    """{name: (value, line)} for each top-level `name = <literal>` found in the file.

    Never runs the file. A name assigned a non-literal raises MetadataError; a name that is
    absent is simply not in the result. The file is read once, through `read_regular`."""
    try:
        data = read_regular(path)
    except RefusedFile as err:
        raise MetadataError(f"{path}: {err}") from err
    return literals_in(data, names, str(path))


def literals_in(data: bytes, names: Iterable[str], where: str = "<source>"
                ) -> dict[str, tuple[Any, int]]:
    """`read_literals` on a file's bytes already read: one parse of the whole file and, when
    it does not parse, work linear in its size to find each assignment on its own."""
    wanted = list(names)
    source = decode_source(data, where)
    try:
        tree = ast.parse(data, filename=where)
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        return {name: found for name in wanted
                if (found := _literal_from_fragment(where, source, name)) is not None}
    found: dict[str, tuple[Any, int]] = {}
    for node in tree.body:
        target, value = assignment(node)
        if target in wanted:
            found[target] = (_evaluate(where, target, value), node.lineno)
    return found


def assignment(node: ast.stmt) -> tuple[str | None, ast.expr | None]:
    """(name, value) of a top-level `NAME = value` or `NAME: T = value`, else (None, None)."""
    if isinstance(node, ast.Assign) and len(node.targets) == 1 \
            and isinstance(node.targets[0], ast.Name):
        return node.targets[0].id, node.value
    if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value:
        return node.target.id, node.value
    return None, None


def _evaluate(path: str | Path, name: str, value: ast.expr) -> Any:
    try:
        return ast.literal_eval(value)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as err:
        raise MetadataError(f"{path}:{value.lineno}: {name} must be a plain literal (strings, "
                            f"numbers, dicts, lists), read without running the file ({err})"
                            ) from err


def _literal_from_fragment(where: str, source: str, name: str) -> tuple[Any, int] | None:
    """The file has a syntax error somewhere: parse `name = ...` on its own. From each line
    that starts such an assignment, the tokenizer finds where the statement ends (it tracks
    brackets and strings), and that fragment alone is parsed, once. A start line inside an
    earlier candidate's statement belongs to it and is not tried again, so however the file
    is broken (an unclosed `(` runs to its end) the work stays linear in its size: growing a
    fragment line by line and re-parsing it each time took hours on a 180 kB file."""
    lines = io.StringIO(source, newline=None).readlines()
    start = re.compile(rf"^{re.escape(name)}\s*(:[^=]*)?=")
    covered = 0          # lines [0, covered) belong to a candidate already tried
    for i, line in enumerate(lines):
        if i < covered or not start.match(line):
            continue
        end = _statement_end(lines, i)
        covered = end if end is not None else len(lines)
        if end is None:  # unclosed to the end of the file: nothing after it can be read
            return None
        try:
            tree = ast.parse("".join(lines[i:end]))
        except (SyntaxError, ValueError, MemoryError, RecursionError):
            continue
        target, value = assignment(tree.body[0]) if len(tree.body) == 1 else (None, None)
        if target == name:
            return _evaluate(where, name, value), i + 1
    return None


def _statement_end(lines: list[str], first: int) -> int | None:
    """The index after the last line of the statement that starts at `lines[first]`, or None
    when it never ends (a bracket or a string left open to the end of the file)."""
    rest = iter(lines[first:])
    try:
        for token in tokenize.generate_tokens(lambda: next(rest, "")):
            if token.type in (tokenize.NEWLINE, tokenize.ENDMARKER):
                return first + token.end[0]
    except (tokenize.TokenError, SyntaxError):
        return None
    return None


def read_literal(path: Path, name: str, default: Any = None) -> Any:
    """One top-level literal of a file (default when absent)."""
    found = read_literals(path, [name])
    return found[name][0] if name in found else default



def set_literal(path: Path, name: str, value: Any) -> None:
    """Rewrite the top-level `name = <literal>` of a file (appending it when absent), keeping
    every other line as it is, atomically (reference/atomic.py)."""
    path = Path(path)
    text = pprint.pformat(value, width=96, sort_dicts=False)
    if ast.literal_eval(text) != value:
        raise MetadataError(f"{name}: {value!r} is not representable as a literal")
    source = path.read_text(encoding="utf-8")
    try:
        tree = ast.parse(source, filename=str(path))
    except SyntaxError as err:
        raise MetadataError(f"{path}:{err.lineno}: cannot rewrite {name}: the file does not "
                            f"parse ({err.msg})") from err
    lines = source.splitlines(keepends=True)
    new = f"{name} = {text}\n".splitlines(keepends=True)
    for node in tree.body:
        if assignment(node)[0] == name:
            lines[node.lineno - 1:node.end_lineno] = new
            break
    else:
        if lines and not lines[-1].endswith("\n"):
            lines[-1] += "\n"
        lines += ["\n", *new]
    from reference.atomic import write_text_atomic  # here: reading needs nothing but stdlib
    write_text_atomic(path, "".join(lines))
