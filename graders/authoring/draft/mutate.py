"""Mutants and semantics-preserving rewrites of the functions in one region of the reference.

A region's functions are found with the project's own region reader (site_render.regions, pure
standard library) and Python's `ast`. Each mutation operator changes one node of one function:

    drop_sqrt       x ** 0.5 -> x,  torch.sqrt(x) -> x,  x.sqrt() -> x
    one_minus       1 - a -> a
    flip_sign       a + b <-> a - b,  -a -> a
    swap_operands   a - b -> b - a,  a / b -> b / a,  [a, b] -> [b, a]
    swap_names      every use of one parameter exchanged with another's (x0 <-> noise)
    shift_index     x[t] -> x[t - 1] / x[t + 1],  x[1:] -> x[2:],  x[0] -> x[1]
    drop_clamp      x.clamp(...) -> x,  torch.clamp(x, ...) -> x

A rewrite changes how a function computes but not what: `** 0.5` as a tensor square root,
commutative operands exchanged, the arithmetic done in float64 and the result cast back. Every
mutant and rewrite is the source of one standalone function (its imports included): the
generator never runs it here, only in the evaluator.
"""

from __future__ import annotations

import ast
import builtins
import copy
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

from site_render.regions import Region, read_regions

REFERENCE = Path(__file__).resolve().parents[2] / "reference" / "diffusion.py"
MODULES = {"math": "import math", "torch": "import torch", "nn": "from torch import nn"}


class RegionNotFound(LookupError):
    """The region named on the command line is not in the reference (the message lists them)."""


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
class RegionFunction:
    """One top-level function of a region, as written in the reference."""
    name: str
    node: ast.FunctionDef
    module_names: frozenset[str]     # every top-level name of reference/diffusion.py

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(a.arg for a in self.node.args.args)


@dataclasses.dataclass(frozen=True)
class Mutant:
    function: str        # the reference function mutated
    mutation: Mutation
    source: str          # a standalone module defining the mutated function as `graded`
    body: str            # the mutated def alone (for fingerprints and the table)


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


# ---- the mutation operators ------------------------------------------------------------------
def _is_const(node: ast.AST, value: float) -> bool:
    return isinstance(node, ast.Constant) and not isinstance(node.value, bool) \
        and isinstance(node.value, (int, float)) and node.value == value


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
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and _is_const(node.right, 0.5):
        return [node.left]
    inner = _is_sqrt_call(node)
    return [inner] if inner is not None else []


def _one_minus(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Sub) and _is_const(node.left, 1):
        return [node.right]
    return []


def _flip_sign(node: ast.AST) -> list[ast.AST]:
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)) \
            and not _is_const(node.left, 1):  # 1 - a is one_minus's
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


def _wrap(node: ast.AST, text: str, least: int) -> str:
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
        want = _shape(expected, graded)
        for wrapped in (False, True):
            text = "".join(self.lines)
            for node, new in sorted(replacements, key=lambda r: self.span(r[0]), reverse=True):
                start, end = self.span(node)
                new_text = f"({new})" if wrapped and not new.startswith("(") else new
                text = text[:start] + new_text + text[end:]
            text = _rename(text, self.fn.name, graded)
            try:
                if _shape(ast.parse(text).body[0], graded) == want:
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


def _shape(node: ast.AST, name: str) -> str:
    return ast.dump(_renamed(node, name), include_attributes=False)


# ---- mutants ---------------------------------------------------------------------------------
def mutants(fn: RegionFunction, graded: str, reference: Path = REFERENCE,
            swappable: Callable[[str, str], bool] | None = None) -> list[Mutant]:
    """Every single-node mutant of `fn`, and every swap of two parameters that `swappable`
    allows (a plausible confusion: arguments of the same kind), deduplicated."""
    source = Source(fn, reference.read_text(encoding="utf-8"))
    found: dict[str, Mutant] = {}
    original = _shape(fn.node, graded)
    nodes = _body_nodes(fn.node)
    for i, node in enumerate(nodes):
        for name, operator in OPERATORS.items():
            for new in operator(node):
                tree = copy.deepcopy(fn.node)
                _replace(tree, _body_nodes(tree)[i], copy.deepcopy(new))
                ast.fix_missing_locations(tree)
                text = source.render([(node, _text_of(source, new))], graded, tree)
                _add(found, fn, tree, graded, original, text,
                     Mutation(name, node.lineno, source.segment(node), _text_of(source, new)))
    params = [p for p in fn.params if any(isinstance(n, ast.Name) and n.id == p for n in nodes)]
    for a_i, a in enumerate(params):
        for b in params[a_i + 1:]:
            if swappable is not None and not swappable(a, b):
                continue
            tree = copy.deepcopy(fn.node)
            for n in _body_nodes(tree):
                if isinstance(n, ast.Name) and n.id in (a, b):
                    n.id = b if n.id == a else a
            uses = [(n, b if n.id == a else a) for n in nodes
                    if isinstance(n, ast.Name) and n.id in (a, b)]
            text = source.render(uses, graded, tree)
            _add(found, fn, tree, graded, original, text,
                 Mutation("swap_names", fn.node.lineno, f"{a} and {b}", f"{b} and {a}"))
    return list(found.values())


def _text_of(source: Source, node: ast.AST) -> str:
    """A replacement's text: built from the original text of the parts it reuses."""
    if hasattr(node, "lineno") and node.lineno and _inside(source, node):
        return source.segment(node)
    if isinstance(node, ast.BinOp) and (kept := _rearranged(source, node)) is not None:
        return kept
    if isinstance(node, ast.BinOp):
        least = _PRECEDENCE.get(type(node.op), 0)
        right_least = least + (0 if isinstance(node.op, (ast.Add, ast.Mult)) else 1)
        left = _wrap(node.left, _text_of(source, node.left), least)
        right = _wrap(node.right, _text_of(source, node.right), right_least)
        symbol = ast.unparse(ast.BinOp(ast.Name("a"), node.op, ast.Name("b")))[2:-2]
        return f"{left} {symbol} {right}"
    if isinstance(node, ast.List):
        return "[" + ", ".join(_text_of(source, e) for e in node.elts) + "]"
    if isinstance(node, ast.Subscript):
        return f"{_text_of(source, node.value)}[{ast.unparse(node.slice)}]"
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
            return (_wrap(new.left, source.segment(new.left), least) + bare
                    + _wrap(new.right, source.segment(new.right), right_least))
    return None


def _inside(source: Source, node: ast.AST) -> bool:
    """True when `node` is a node of the reference itself (not one an operator made)."""
    return any(n is node for n in ast.walk(source.fn.node))


def _body_nodes(fn: ast.FunctionDef) -> list[ast.AST]:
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


def _replace(tree: ast.AST, old: ast.AST, new: ast.AST) -> None:
    parent, field, index = _parents(tree)[id(old)]
    if index is None:
        setattr(parent, field, new)
    else:
        getattr(parent, field)[index] = new


def _add(found: dict[str, Mutant], fn: RegionFunction, tree: ast.FunctionDef, graded: str,
         original: str, text: str, mutation: Mutation) -> None:
    shape = _shape(tree, graded)
    if shape == original or shape in found:
        return
    found[shape] = Mutant(fn.name, mutation, standalone(fn, tree, graded, text), text)


# ---- semantics-preserving rewrites -----------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Rewrite:
    name: str            # the variant's file name, correct_<name>.py
    summary: str
    source: str


def _tensor_sqrt(source: Source, node: ast.AST) -> ast.AST | None:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and _is_const(node.right, 0.5):
        return ast.Call(ast.Attribute(node.left, "sqrt", ast.Load()), [], [])
    return None


def _sqrt_inputs(fn: RegionFunction) -> list[str]:
    """The parameters under a `** 0.5`, directly or through one local assignment."""
    bases = [n.left for n in ast.walk(fn.node) if isinstance(n, ast.BinOp)
             and isinstance(n.op, ast.Pow) and _is_const(n.right, 0.5)]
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
    nodes = _body_nodes(fn.node)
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
    copies = _body_nodes(tree)
    replacements = []
    for i in chosen:
        new = rule(source, nodes[i])
        replacements.append((nodes[i], _rewrite_text(source, new)))
        _replace(tree, copies[i], rule(source, copies[i]))
    ast.fix_missing_locations(tree)
    return standalone(fn, tree, graded, source.render(replacements, graded, tree))


def _rewrite_text(source: Source, node: ast.AST) -> str:
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
            and node.func.attr == "sqrt" and not node.args:
        inner = node.func.value
        return f"{_wrap(inner, _text_of(source, inner), 5)}.sqrt()"
    return _text_of(source, node)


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
