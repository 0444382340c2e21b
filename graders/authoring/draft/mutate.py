"""Mutants of the functions in one region of the reference.

A region's functions are found with the project's own region reader (site_render.regions, pure
standard library) and Python's `ast`. Each mutation operator changes one node of one function:

    drop_sqrt       x ** 0.5 -> x,  torch.sqrt(x) -> x,  x.sqrt() -> x
    one_minus       1 - a -> a
    flip_sign       a + b <-> a - b,  -a -> a
    swap_operands   a - b -> b - a,  a / b -> b / a,  [a, b] -> [b, a]
    swap_names      every use of one parameter exchanged with another's (x0 <-> noise)
    shift_index     x[t] -> x[t - 1] / x[t + 1],  x[1:] -> x[2:],  x[0] -> x[1]
    drop_clamp      x.clamp(...) -> x,  torch.clamp(x, ...) -> x

Every mutant is the source of one standalone function (its imports included): the generator
never runs it here, only in the evaluator. Reading the region and rendering a changed function
is region.py; the semantics-preserving rewrites (the correct variants) are rewrites.py.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
from collections.abc import Callable
from pathlib import Path

from graders.authoring.draft.region import (
    REFERENCE,
    RegionFunction,
    Source,
    body_nodes,
    is_const,
    replace_node,
    shape_of,
    standalone,
    text_of,
)


@dataclasses.dataclass(frozen=True)
class Mutation:
    operator: str
    line: int            # line of reference/diffusion.py
    before: str          # the expression as written
    after: str           # the expression as mutated

    def describe(self) -> str:
        return f"{self.operator}: `{self.before}` -> `{self.after}` (line {self.line})"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Mutant:
    function: str        # the reference function mutated
    mutation: Mutation
    source: str          # a standalone module defining the mutated function as `graded`
    body: str            # the mutated def alone (for fingerprints and the table)


# ---- the mutation operators ------------------------------------------------------------------
def _is_sqrt_call(node: ast.AST) -> ast.expr | None:
    """The argument of torch.sqrt(x) / x.sqrt(), else None."""
    if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute) \
            or node.func.attr != "sqrt":
        return None
    if isinstance(node.func.value, ast.Name) and node.func.value.id in ("torch", "math") \
            and len(node.args) == 1:
        return node.args[0]
    return node.func.value if not node.args else None


def _drop_sqrt(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and is_const(node.right, 0.5):
        return [node.left]
    inner = _is_sqrt_call(node)
    return [inner] if inner is not None else []


def _one_minus(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Sub) and is_const(node.left, 1):
        return [node.right]
    return []


def _flip_sign(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)) \
            and not is_const(node.left, 1):  # 1 - a is one_minus's
        op = ast.Sub() if isinstance(node.op, ast.Add) else ast.Add()
        return [ast.BinOp(node.left, op, node.right)]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return [node.operand]
    return []


def _swap_operands(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Sub, ast.Div)) \
            and not isinstance(node.left, ast.Constant):  # 1 - a -> a - 1 is not plausible
        return [ast.BinOp(node.right, node.op, node.left)]
    if isinstance(node, ast.List) and len(node.elts) == 2:
        return [ast.List([node.elts[1], node.elts[0]], node.ctx)]
    return []


def _shift_index(node: ast.AST) -> list[ast.AST]:
    if not isinstance(node, ast.Subscript):
        return []
    index = node.slice
    out: list[ast.expr] = []
    if isinstance(index, ast.Slice):
        for field in ("lower", "upper"):
            bound = getattr(index, field)
            if isinstance(bound, ast.Constant) and isinstance(bound.value, int):
                shifted = copy.deepcopy(index)
                setattr(shifted, field, ast.Constant(bound.value + 1))
                out.append(shifted)
            elif isinstance(bound, ast.UnaryOp) and isinstance(bound.op, ast.USub) \
                    and isinstance(bound.operand, ast.Constant):
                shifted = copy.deepcopy(index)
                setattr(shifted, field, ast.Constant(-bound.operand.value + 1) if
                        bound.operand.value != 1 else None)
                out.append(shifted)
    elif isinstance(index, ast.Constant) and isinstance(index.value, int):
        out.append(ast.Constant(index.value + 1))
    elif isinstance(index, ast.Name):
        out += [ast.BinOp(index, ast.Sub(), ast.Constant(1)),
                ast.BinOp(index, ast.Add(), ast.Constant(1))]
    return [ast.Subscript(node.value, s, node.ctx) for s in out]


def _drop_clamp(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
            and node.func.attr in ("clamp", "clamp_", "clip"):
        if isinstance(node.func.value, ast.Name) and node.func.value.id == "torch":
            return [node.args[0]] if node.args else []
        return [node.func.value]
    return []


OPERATORS: dict[str, Callable[[ast.AST], list[ast.AST]]] = {
    "drop_sqrt": _drop_sqrt, "one_minus": _one_minus, "flip_sign": _flip_sign,
    "swap_operands": _swap_operands, "shift_index": _shift_index, "drop_clamp": _drop_clamp,
}


# ---- mutants ---------------------------------------------------------------------------------
def mutants(fn: RegionFunction, graded: str, reference: Path = REFERENCE,
            swappable: Callable[[str, str], bool] | None = None) -> list[Mutant]:
    """Every single-node mutant of `fn`, and every swap of two parameters that `swappable`
    allows (a plausible confusion: arguments of the same kind), deduplicated."""
    source = Source(fn, reference.read_text(encoding="utf-8"))
    found: dict[str, Mutant] = {}
    original = shape_of(fn.node, graded)
    nodes = body_nodes(fn.node)
    for i, node in enumerate(nodes):
        for name, operator in OPERATORS.items():
            for new in operator(node):
                tree = copy.deepcopy(fn.node)
                replace_node(tree, body_nodes(tree)[i], copy.deepcopy(new))
                ast.fix_missing_locations(tree)
                text = source.render([(node, text_of(source, new))], graded, tree)
                _add(found, fn, tree, graded, original, text,
                     Mutation(name, node.lineno, source.segment(node), text_of(source, new)))
    params = [p for p in fn.params if any(isinstance(n, ast.Name) and n.id == p for n in nodes)]
    for a_i, a in enumerate(params):
        for b in params[a_i + 1:]:
            if swappable is not None and not swappable(a, b):
                continue
            tree = copy.deepcopy(fn.node)
            for n in body_nodes(tree):
                if isinstance(n, ast.Name) and n.id in (a, b):
                    n.id = b if n.id == a else a
            uses = [(n, b if n.id == a else a) for n in nodes
                    if isinstance(n, ast.Name) and n.id in (a, b)]
            text = source.render(uses, graded, tree)
            _add(found, fn, tree, graded, original, text,
                 Mutation("swap_names", fn.node.lineno, f"{a} and {b}", f"{b} and {a}"))
    return list(found.values())


def _add(found: dict[str, Mutant], fn: RegionFunction, tree: ast.FunctionDef, graded: str,
         original: str, text: str, mutation: Mutation) -> None:
    shape = shape_of(tree, graded)
    if shape == original or shape in found:
        return
    found[shape] = Mutant(fn.name, mutation, standalone(fn, tree, graded, text), text)
