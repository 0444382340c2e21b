"""Semantics-preserving rewrites of a region's function: the correct variants of a drafted
bug hunt's kill matrix.

A rewrite changes how a function computes but not what: `** 0.5` as a tensor square root,
commutative operands exchanged, the arithmetic done in float64 and the result cast back.
Each is the source of one standalone function (region.py), run only in the evaluator.
Also here: a module's docstring replaced (a mutant must not keep the formula it breaks).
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
    standalone,
    text_of,
    wrap_node,
)


@dataclasses.dataclass(frozen=True)
class Rewrite:
    name: str            # the variant's file name, correct_<name>.py
    summary: str
    source: str


def _tensor_sqrt(source: Source, node: ast.AST) -> ast.AST | None:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and is_const(node.right, 0.5):
        return ast.Call(ast.Attribute(node.left, "sqrt", ast.Load()), [], [])
    return None


def _sqrt_inputs(fn: RegionFunction) -> list[str]:
    """The parameters under a `** 0.5`, directly or through one local assignment."""
    bases = [n.left for n in ast.walk(fn.node) if isinstance(n, ast.BinOp)
             and isinstance(n.op, ast.Pow) and is_const(n.right, 0.5)]
    names = {s.id for b in bases for s in ast.walk(b) if isinstance(s, ast.Name)}
    for stmt in fn.node.body:
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 \
                and isinstance(stmt.targets[0], ast.Name) and stmt.targets[0].id in names:
            names |= {s.id for s in ast.walk(stmt.value) if isinstance(s, ast.Name)}
    return [p for p in fn.params if p in names]


def _with_tensors(text: str, params: list[str]) -> str:
    """The def `text` with `p = torch.as_tensor(p)` for each of `params` first (after the
    docstring): a Python float has no .sqrt(), a tensor does."""
    node = ast.parse(text).body[0]
    body = node.body
    first = body[1] if len(body) > 1 and isinstance(body[0], ast.Expr) \
        and isinstance(body[0].value, ast.Constant) else body[0]
    lines = text.splitlines(keepends=True)
    indent = " " * first.col_offset
    lines[first.lineno - 1:first.lineno - 1] = [f"{indent}{p} = torch.as_tensor({p})\n"
                                                 for p in params]
    return "".join(lines)


def _commuted(source: Source, node: ast.AST) -> ast.AST | None:
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Mult)):
        return ast.BinOp(node.right, node.op, node.left)
    return None


def _rewrite_all(fn: RegionFunction, source: Source, graded: str, rule: Callable,
                 outermost: bool) -> str | None:
    """`rule` applied at every node it matches (only the outermost match of each statement
    with `outermost`); the rendered def, or None when nothing matched."""
    nodes = body_nodes(fn.node)
    chosen: list[int] = []
    covered: set[int] = set()
    for i, node in enumerate(nodes):
        if id(node) in covered or rule(source, node) is None:
            continue
        chosen.append(i)
        if outermost:
            covered |= {id(n) for n in ast.walk(node)}
    if not chosen:
        return None
    tree = copy.deepcopy(fn.node)
    copies = body_nodes(tree)
    replacements = []
    for i in chosen:
        new = rule(source, nodes[i])
        replacements.append((nodes[i], _rewrite_text(source, new)))
        replace_node(tree, copies[i], rule(source, copies[i]))
    ast.fix_missing_locations(tree)
    return standalone(fn, tree, graded, source.render(replacements, graded, tree))


def _rewrite_text(source: Source, node: ast.AST) -> str:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
            and node.func.attr == "sqrt" and not node.args:
        inner = node.func.value
        return f"{wrap_node(inner, text_of(source, inner), 5)}.sqrt()"
    return text_of(source, node)


def rewrites(fn: RegionFunction, graded: str, reference: Path = REFERENCE) -> list[Rewrite]:
    """The reference function written differently, each meant to pass its grader."""
    source = Source(fn, reference.read_text(encoding="utf-8"))
    out = []
    sqrt = _rewrite_all(fn, source, graded, _tensor_sqrt, outermost=False)
    if sqrt:
        head, _, text = sqrt.partition("\n\n\n")
        params = _sqrt_inputs(fn)
        text = _with_tensors(text, params)
        out.append(Rewrite("correct_tensor_sqrt", f"{', '.join(params)} made tensors "
                           "(torch.as_tensor), every ** 0.5 as .sqrt()",
                           standalone(fn, fn.node, graded, text, extra=frozenset({"torch"}))))
    commuted = _rewrite_all(fn, source, graded, _commuted, outermost=True)
    if commuted:
        out.append(Rewrite("correct_commuted", "the operands of the outermost + or * of each "
                           "statement exchanged", commuted))
    out.append(Rewrite("correct_float64_inside", "the same arithmetic in float64, the result "
                       "cast back to the dtype the inputs ask for",
                       _float64_inside(fn, graded, source)))
    return out


class _Float64(ast.NodeTransformer):
    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.value, ast.Name) and node.value.id == "torch" and node.attr == "float32":
            return ast.Attribute(node.value, "float64", node.ctx)
        return node

    def visit_Call(self, node: ast.Call) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.func, ast.Attribute) and node.func.attr == "float" and not node.args:
            return ast.Call(ast.Attribute(node.func.value, "double", ast.Load()), [], [])
        return node


def _float64_inside(fn: RegionFunction, graded: str, source: Source) -> str:
    """The function's body run on float64 copies of its floating tensors (float32 constants
    and .float() promoted too); the result cast to the first floating tensor argument's dtype,
    or to float32 when there is none (what the reference returns then)."""
    inner = _Float64().visit(copy.deepcopy(fn.node))
    ast.fix_missing_locations(inner)
    replacements = []
    for node in ast.walk(fn.node):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id == "torch" and node.attr == "float32":
            replacements.append((node, "torch.float64"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                and node.func.attr == "float" and not node.args:
            replacements.append((node, f"{source.segment(node.func.value)}.double()"))
    text = source.render(replacements, "_in_float64", inner)
    params = ", ".join(fn.params) + ("," if len(fn.params) == 1 else "")
    signature = ast.unparse(fn.node.args).replace("=", " = ")
    wrapper = (
        f"def {graded}({signature}):\n"
        '    """The same computation in float64, cast back at the end."""\n'
        f"    args = ({params})\n"
        "    floating = [a for a in args\n"
        "                if isinstance(a, torch.Tensor) and a.is_floating_point()]\n"
        "    dtype = floating[0].dtype if floating else torch.float32\n"
        "    wide = [a.double() if isinstance(a, torch.Tensor) and a.is_floating_point() else a\n"
        "            for a in args]\n"
        "    return _in_float64(*wide).to(dtype)\n")
    module = standalone(fn, inner, "_in_float64", text, extra=frozenset({"torch"}))
    return module + "\n\n" + wrapper


def replace_docstring(source: str, function: str, doc: str) -> str:
    """`source` (a module) with the docstring of its def `function` replaced by `doc`: a
    mutant must not keep a docstring that states the formula it breaks."""
    tree = ast.parse(source)
    node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == function)
    first = node.body[0] if node.body else None
    lines = source.splitlines(keepends=True)
    indent = " " * node.body[0].col_offset
    new = [f'{indent}"""{doc}"""\n']
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
            and isinstance(first.value.value, str):
        lines[first.lineno - 1:first.end_lineno] = new
    else:
        lines[node.body[0].lineno - 1:node.body[0].lineno - 1] = new
    return "".join(lines)
