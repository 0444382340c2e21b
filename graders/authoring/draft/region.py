"""The functions of one region of the reference, and their text with spans replaced: what
mutate.py and rewrites.py change and render.

A region's functions are found with the project's own region reader (site_render.regions,
pure standard library) and Python's `ast`. A changed function is rendered in the
reference's own layout, each changed node's span replaced by its new text (parenthesised
only where the meaning needs it), and `standalone` makes it one module with the imports it
needs: the generator never runs it here, only in the evaluator.
"""

from __future__ import annotations

import ast
import builtins
import copy
import dataclasses
from collections.abc import Iterator
from pathlib import Path

from site_render.regions import Region, read_regions

REFERENCE = Path(__file__).resolve().parents[3] / "reference" / "diffusion.py"
MODULES = {"math": "import math", "torch": "import torch", "nn": "from torch import nn"}


class RegionNotFound(LookupError):
    """The region named on the command line is not in the reference (the message lists them)."""


@dataclasses.dataclass(frozen=True)
class RegionFunction:
    """One top-level function of a region, as written in the reference."""
    name: str
    node: ast.FunctionDef
    module_names: frozenset[str]     # every top-level name of reference/diffusion.py

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(a.arg for a in self.node.args.args)


# ---- the region ------------------------------------------------------------------------------
def region_functions(region: str, reference: Path = REFERENCE) -> list[RegionFunction]:
    """The top-level functions defined inside `region` of the reference, in file order."""
    regions = {r.name: r for r in read_regions(reference, "reference/diffusion.py")}
    if region not in regions:
        raise RegionNotFound(f"no region {region!r} in reference/diffusion.py; its regions: "
                             f"{', '.join(regions)}")
    found: Region = regions[region]
    tree = ast.parse(reference.read_text(encoding="utf-8"))
    names = frozenset(_top_level_names(tree))
    return [RegionFunction(node.name, node, names) for node in tree.body
            if isinstance(node, ast.FunctionDef) and found.start < node.lineno < found.end]


def _top_level_names(tree: ast.Module) -> Iterator[str]:
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            yield node.name
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                for sub in ast.walk(target):
                    if isinstance(sub, ast.Name):
                        yield sub.id


def standalone(fn: RegionFunction, node: ast.FunctionDef, graded: str,
               text: str | None = None, extra: frozenset[str] = frozenset()) -> str:
    """A module defining `node` as `graded`, with the imports its free names need: the
    libraries by their usual names, the reference's own names from reference.diffusion.
    `text`: the def as it should read (the reference's own layout); else ast.unparse.
    `extra`: libraries to import whatever the def uses (for code appended after it)."""
    if text is None:
        node = copy.deepcopy(node)
        node.name = graded
        ast.fix_missing_locations(node)
        text = ast.unparse(node)
    free = _free_names(node) - set(dir(builtins))
    # Libraries also for names only annotations use: a linter counts those as uses.
    libraries = free | extra | (_annotation_names(node) & set(MODULES))
    groups = [["from __future__ import annotations"],
              [MODULES[n] for n in ("math",) if n in libraries],
              [MODULES[n] for n in ("torch", "nn") if n in libraries]]
    ours = sorted(n for n in free if n not in MODULES and n in fn.module_names and n != fn.name)
    if ours:
        groups.append([f"from reference.diffusion import {', '.join(ours)}"])
    head = "\n\n".join("\n".join(g) for g in groups if g)  # isort's groups, in its order
    return head + "\n\n\n" + text.rstrip("\n") + "\n"


def _annotation_names(node: ast.FunctionDef) -> set[str]:
    args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]
    notes = [a.annotation for a in args if a.annotation is not None]
    notes += [node.returns] if node.returns is not None else []
    return {sub.id for note in notes for sub in ast.walk(note) if isinstance(sub, ast.Name)}


def _free_names(node: ast.FunctionDef) -> set[str]:
    """Names the function reads but does not bind. Annotations are left out: the candidate
    file's future import keeps them unevaluated, so they need no import."""
    args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]
    bound = {a.arg for a in args}
    evaluated = [*node.body, *node.decorator_list, *node.args.defaults,
                 *[d for d in node.args.kw_defaults if d is not None]]
    loads, stores = set(), set()
    for stmt in evaluated:
        for sub in ast.walk(stmt):
            if isinstance(sub, ast.Name):
                (stores if isinstance(sub.ctx, ast.Store) else loads).add(sub.id)
            elif isinstance(sub, ast.arg):
                stores.add(sub.arg)
    return loads - bound - stores


# ---- rendering: the reference's own text, with the changed spans replaced -------------------
_ATOMIC = (ast.Name, ast.Constant, ast.Call, ast.Attribute, ast.Subscript, ast.List, ast.Tuple)
_PRECEDENCE = {ast.Add: 1, ast.Sub: 1, ast.Mult: 2, ast.Div: 2, ast.FloorDiv: 2, ast.Mod: 2,
               ast.Pow: 4}


def _precedence(node: ast.AST) -> int:
    if isinstance(node, ast.BinOp):
        return _PRECEDENCE.get(type(node.op), 0)
    if isinstance(node, ast.UnaryOp):
        return 3
    return 5 if isinstance(node, _ATOMIC) else 0


def wrap_node(node: ast.AST, text: str, least: int) -> str:
    return text if _precedence(node) >= least else f"({text})"


class Source:
    """The text of one function of the reference, and spans of it replaced."""

    def __init__(self, fn: RegionFunction, text: str):
        self.fn = fn
        node = fn.node
        self.first = min([node.lineno] + [d.lineno for d in node.decorator_list])
        self.lines = text.splitlines(keepends=True)[self.first - 1:node.end_lineno]

    def _offset(self, line: int, col: int) -> int:
        # ast columns count UTF-8 bytes
        before = "".join(self.lines[:line - self.first])
        return len(before) + len(self.lines[line - self.first].encode()[:col].decode())

    def span(self, node: ast.AST) -> tuple[int, int]:
        return (self._offset(node.lineno, node.col_offset),
                self._offset(node.end_lineno, node.end_col_offset))

    def segment(self, node: ast.AST) -> str:
        start, end = self.span(node)
        return "".join(self.lines)[start:end]

    def render(self, replacements: list[tuple[ast.AST, str]], graded: str,
               expected: ast.FunctionDef) -> str:
        """The def with each node's span replaced by its text (parenthesised only where the
        meaning needs it) and renamed to `graded`; checked against the `expected` tree."""
        want = shape_of(expected, graded)
        for wrapped in (False, True):
            text = "".join(self.lines)
            for node, new in sorted(replacements, key=lambda r: self.span(r[0]), reverse=True):
                start, end = self.span(node)
                new_text = f"({new})" if wrapped and not new.startswith("(") else new
                text = text[:start] + new_text + text[end:]
            text = _rename(text, self.fn.name, graded)
            try:
                if shape_of(ast.parse(text).body[0], graded) == want:
                    return text
            except SyntaxError:
                continue
        return ast.unparse(_renamed(expected, graded))  # a layout the spans cannot express


def _rename(text: str, old: str, new: str) -> str:
    return text.replace(f"def {old}(", f"def {new}(", 1)


def _renamed(node: ast.FunctionDef, name: str) -> ast.FunctionDef:
    node = copy.deepcopy(node)
    node.name = name
    return ast.fix_missing_locations(node)


def shape_of(node: ast.AST, name: str) -> str:
    return ast.dump(_renamed(node, name), include_attributes=False)


# ---- a changed node: its text, its place -----------------------------------------------------
def is_const(node: ast.AST, value: float) -> bool:
    return isinstance(node, ast.Constant) and not isinstance(node.value, bool) \
        and isinstance(node.value, (int, float)) and node.value == value


def text_of(source: Source, node: ast.AST) -> str:
    """A replacement's text: built from the original text of the parts it reuses."""
    if hasattr(node, "lineno") and node.lineno and _inside(source, node):
        return source.segment(node)
    if isinstance(node, ast.BinOp) and (kept := _rearranged(source, node)) is not None:
        return kept
    if isinstance(node, ast.BinOp):
        least = _PRECEDENCE.get(type(node.op), 0)
        right_least = least + (0 if isinstance(node.op, (ast.Add, ast.Mult)) else 1)
        left = wrap_node(node.left, text_of(source, node.left), least)
        right = wrap_node(node.right, text_of(source, node.right), right_least)
        symbol = ast.unparse(ast.BinOp(ast.Name("a"), node.op, ast.Name("b")))[2:-2]
        return f"{left} {symbol} {right}"
    if isinstance(node, ast.List):
        return "[" + ", ".join(text_of(source, e) for e in node.elts) + "]"
    if isinstance(node, ast.Subscript):
        return f"{text_of(source, node.value)}[{ast.unparse(node.slice)}]"
    return ast.unparse(node)


def _symbol(op: ast.operator) -> str:
    return ast.unparse(ast.BinOp(ast.Name("a"), op, ast.Name("b")))[2:-2]


def _rearranged(source: Source, new: ast.BinOp) -> str | None:
    """The text of a binary operation made from an original one by changing its operator or
    exchanging its operands, keeping the original's line breaks between them; None when it
    is not such an operation."""
    text = "".join(source.lines)
    for orig in ast.walk(source.fn.node):
        if not isinstance(orig, ast.BinOp):
            continue
        left, right = source.span(orig.left), source.span(orig.right)
        gap = text[left[1]:right[0]]
        if orig.left is new.left and orig.right is new.right:
            old_symbol, new_symbol = _symbol(orig.op), _symbol(new.op)
            if gap.count(old_symbol) != 1:
                return None
            start, end = source.span(orig)
            return text[start:left[1]] + gap.replace(old_symbol, new_symbol) + text[right[0]:end]
        if orig.left is new.right and orig.right is new.left and type(orig.op) is type(new.op):
            least = _PRECEDENCE.get(type(new.op), 0)
            right_least = least + (0 if isinstance(new.op, (ast.Add, ast.Mult)) else 1)
            bare = gap.replace("(", "").replace(")", "")  # the operands bring their own
            return (wrap_node(new.left, source.segment(new.left), least) + bare
                    + wrap_node(new.right, source.segment(new.right), right_least))
    return None


def _inside(source: Source, node: ast.AST) -> bool:
    """True when `node` is a node of the reference itself (not one an operator made)."""
    return any(n is node for n in ast.walk(source.fn.node))


def body_nodes(fn: ast.FunctionDef) -> list[ast.AST]:
    """The nodes a mutation may touch: the body (not the docstring, the signature or the
    decorators), in a fixed order."""
    body = fn.body[1:] if fn.body and isinstance(fn.body[0], ast.Expr) \
        and isinstance(fn.body[0].value, ast.Constant) else fn.body
    return [node for stmt in body for node in ast.walk(stmt)]


def _parents(tree: ast.AST) -> dict[int, tuple[ast.AST, str, int | None]]:
    out = {}
    for parent in ast.walk(tree):
        for field, value in ast.iter_fields(parent):
            if isinstance(value, list):
                for i, child in enumerate(value):
                    if isinstance(child, ast.AST):
                        out[id(child)] = (parent, field, i)
            elif isinstance(value, ast.AST):
                out[id(value)] = (parent, field, None)
    return out


def replace_node(tree: ast.AST, old: ast.AST, new: ast.AST) -> None:
    parent, field, index = _parents(tree)[id(old)]
    if index is None:
        setattr(parent, field, new)
    else:
        getattr(parent, field)[index] = new
