"""A predict-then-run exercise file's definitions, with none of its code run in this process.

Its plain data (EXERCISE, RUNS, NUMBERS, the function each choice's PREDICATES and CLAIMS name,
and those functions' docstrings) are read from its syntax tree: literals, names of earlier
top-level literals and `*name` inside a list, as the exercise files are written. Its predicates
are code, so they run only in an evaluator child (graders.evaluator: bubblewrap when it works),
which gets the measurements as JSON bytes and answers with JSON bytes, checked here before any
use. An exercise file (a suggested one may come from anyone; a submitted checkout has its own)
so never runs in the process that grades, as whoever grades.
"""

from __future__ import annotations

import ast
import atexit
import hashlib
import json
import math
import tempfile
from pathlib import Path
from typing import Any

from graders.metadata.files import RefusedFile, assignment, read_regular

ANSWER_LIMIT = 100_000     # bytes of one verdict the child may send (a few dozen are needed)
CALL_S = 10.0              # seconds one evaluation of the predicates may take
MAX_CHILDREN = 2           # evaluator children kept open at once (each has torch imported)


class ExerciseDefinitionError(Exception):
    """An exercise file that cannot be graded as predict-then-run (an authoring problem)."""


class PredicateError(ValueError):
    """A predicate or claim raised on a measurement (its message says which error)."""


class _NotPlain(Exception):
    pass


def _plain(node: ast.expr, known: dict[str, Any]) -> Any:
    """The value of a literal expression in which a name stands for an earlier top-level
    literal and `*name` may splice one into a list or tuple; _NotPlain for anything else."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        if node.id not in known:
            raise _NotPlain(node.id)
        return known[node.id]
    if isinstance(node, (ast.List, ast.Tuple, ast.Set)):
        items: list = []
        for element in node.elts:
            if isinstance(element, ast.Starred):
                inner = _plain(element.value, known)
                if not isinstance(inner, (list, tuple)):
                    raise _NotPlain("*")
                items += inner
            else:
                items.append(_plain(element, known))
        return {ast.List: list, ast.Tuple: tuple, ast.Set: set}[type(node)](items)
    if isinstance(node, ast.Dict):
        out: dict = {}
        for key, value in zip(node.keys, node.values, strict=True):
            if key is None:  # {**name}
                inner = _plain(value, known)
                if not isinstance(inner, dict):
                    raise _NotPlain("**")
                out.update(inner)
            else:
                out[_plain(key, known)] = _plain(value, known)
        return out
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _plain(node.operand, known)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _NotPlain("sign")
        return -value if isinstance(node.op, ast.USub) else value
    raise _NotPlain(type(node).__name__)


class Definition:
    """What the trusted side knows of one exercise file: its plain data, the names and
    docstrings of its rules, and (lazily) the evaluator child that runs them."""

    def __init__(self, path: Path, data: bytes):
        self.path, self.data = path, data
        try:
            tree = ast.parse(data, filename=str(path))
        except (SyntaxError, ValueError, MemoryError, RecursionError) as err:
            raise ExerciseDefinitionError(f"{path}: does not parse ({err})") from None
        known: dict[str, Any] = {}
        code: dict[str, ast.expr] = {}
        self.docs: dict[str, str] = {}   # top-level function -> its docstring
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                self.docs[node.name] = ast.get_docstring(node) or ""
                known.pop(node.name, None)
                continue
            target, value = assignment(node)
            if target is None or value is None:
                continue
            code[target] = value
            try:
                known[target] = _plain(value, known)
            except (_NotPlain, TypeError, RecursionError):  # TypeError: an unhashable key
                known.pop(target, None)
        self.values = known
        self.rules = self._rules(code.get("PREDICATES"), "PREDICATES")
        claims = code.get("CLAIMS")
        self.claims: dict[str, list[str]] = {}
        if claims is not None:
            if not isinstance(claims, ast.Dict):
                raise ExerciseDefinitionError(f"{path}: CLAIMS must be written as a dict "
                                              "{CHOICE: [function, ...]} (it is read, not run)")
            for key, value in zip(claims.keys, claims.values, strict=True):
                if not (isinstance(key, ast.Constant) and isinstance(key.value, str)
                        and isinstance(value, ast.List)
                        and all(isinstance(e, ast.Name) for e in value.elts)):
                    raise ExerciseDefinitionError(f"{path}: CLAIMS must map a choice to a list "
                                                  "of the file's functions, by name")
                self.claims[key.value] = [e.id for e in value.elts]  # type: ignore[attr-defined]
        self._evaluator: Any = None
        self._function: Any = None
        self._last: tuple[str, dict] | None = None

    def _rules(self, node: ast.expr | None, name: str) -> dict[str, str] | None:
        if node is None:
            return None
        if not isinstance(node, ast.Dict) or not all(
                isinstance(k, ast.Constant) and isinstance(k.value, str)
                and isinstance(v, ast.Name) for k, v in zip(node.keys, node.values,
                                                            strict=True)):
            raise ExerciseDefinitionError(f"{self.path}: {name} must be written as a dict "
                                          "{CHOICE: function, ...} of the file's functions, "
                                          "by name (it is read, not run)")
        return {k.value: v.id for k, v in zip(node.keys, node.values,  # type: ignore
                                              strict=True)}

    def defined(self, function: str) -> bool:
        return function in self.docs

    # ---- the rules, run in an evaluator child ------------------------------------------------
    def verdict(self, metrics: dict) -> dict:
        """{"holds": {choice: bool}, "claims": {choice: [bool, ...]}} of the file's own rules
        on `metrics`, computed in the child (the last answer is kept: every rule of one
        measurement is asked at once). PredicateError when one of them raised."""
        key = json.dumps(metrics, sort_keys=True, default=str)
        if self._last is None or self._last[0] != key:
            self._last = (key, self._ask(key.encode("utf-8")))
        answer = self._last[1]
        if "error" in answer:
            raise PredicateError(answer["error"])
        return answer

    def probe(self) -> None:
        """Load the file in its evaluator child now (ExerciseDefinitionError when it does not
        load there): what the promotion gate asks before it measures anything."""
        from graders.evaluator.errors import LearnerProblem, LearnerStopped
        try:
            self._loaded()
        except (LearnerProblem, LearnerStopped) as err:
            self.close()
            raise ExerciseDefinitionError(f"{self.path}: cannot be loaded ({err})") from None

    def _loaded(self) -> Any:
        """The child's judge function, the child started and the file loaded on first use."""
        from graders.evaluator.process import Evaluator, Limits
        if self._function is None:
            while len(_OPEN) >= MAX_CHILDREN:  # the least recently started one goes
                _OPEN[0].close()
            self._evaluator = Evaluator(limits=Limits(call_s=CALL_S))
            _OPEN.append(self)
            with tempfile.TemporaryDirectory(prefix="z2r-rules-") as tmp:
                rules = Path(tmp) / "rules.py"
                rules.write_bytes(self.data.rstrip(b"\n") + b"\n\n" + JUDGE.encode())
                self._evaluator.add("rules.py", rules)  # a private copy, made now
            self._function = self._evaluator.load("rules.py", "_z2r_judge", ("data",),
                                                  display=self.path.name)
        return self._function

    def _ask(self, raw: bytes) -> dict:
        import torch

        from graders.evaluator.errors import LearnerProblem, LearnerStopped
        try:
            out = self._loaded()(torch.tensor(list(raw), dtype=torch.uint8))
        except (LearnerProblem, LearnerStopped) as err:
            self.close()
            raise ExerciseDefinitionError(f"{self.path}: its predicates could not be "
                                          f"evaluated ({err})") from None
        return self._checked(out)

    def _checked(self, out: Any) -> dict:
        """The child's answer, as plain data of the expected shape, or an authoring error."""
        import torch
        bad = ExerciseDefinitionError(f"{self.path}: its predicates gave no usable answer")
        if not isinstance(out, torch.Tensor) or out.dim() != 1 or out.numel() > ANSWER_LIMIT:
            raise bad
        values = out.to(torch.float64).tolist()
        if not all(math.isfinite(v) and v == int(v) and 0 <= v <= 255 for v in values):
            raise bad
        try:
            answer = json.loads(bytes(int(v) for v in values).decode("utf-8"))
        except ValueError:
            raise bad from None
        if isinstance(answer, dict) and set(answer) == {"error"} \
                and isinstance(answer["error"], str):
            return {"error": answer["error"][:500]}
        rules, claims = self.rules or {}, self.claims
        if not (isinstance(answer, dict) and set(answer) == {"holds", "claims"}
                and isinstance(answer["holds"], dict) and set(answer["holds"]) == set(rules)
                and all(isinstance(v, bool) for v in answer["holds"].values())
                and isinstance(answer["claims"], dict) and set(answer["claims"]) == set(claims)
                and all(isinstance(v, list) and len(v) == len(claims[c])
                        and all(isinstance(b, bool) for b in v)
                        for c, v in answer["claims"].items())):
            raise bad
        return answer

    def close(self) -> None:
        """Stop the child (a later verdict starts another)."""
        if self in _OPEN:
            _OPEN.remove(self)
        if self._evaluator is not None:
            self._evaluator.close()
        self._evaluator = self._function = None


# Appended to a private copy of the exercise file in the child: the file's rules on one
# measurement, as JSON bytes (a tensor of byte values is what crosses the wire).
JUDGE = '''
def _z2r_judge(data):
    import json as _json

    import torch as _torch
    metrics = _json.loads(bytes(data.to(_torch.uint8).tolist()).decode("utf-8"))
    try:
        answer = {"holds": {str(c): bool(f(metrics)) for c, f in PREDICATES.items()},
                  "claims": {str(c): [bool(f(metrics)) for f in fs]
                             for c, fs in dict(globals().get("CLAIMS", {})).items()}}
    except Exception as err:
        answer = {"error": f"{type(err).__name__}: {err}"}
    raw = _json.dumps(answer).encode("utf-8")
    return _torch.tensor(list(raw), dtype=_torch.float64)
'''

_OPEN: list[Definition] = []     # those whose child is running, oldest first
_READ: dict[str, Definition] = {}


@atexit.register
def close_all() -> None:
    """Stop every definition's child (at exit, and at the end of a pytest session)."""
    for definition in list(_OPEN):
        definition.close()


def read_definition(path: Path) -> Definition:
    """The file's Definition (one per distinct content in this process, so a class's records
    share one evaluator child per exercise). ExerciseDefinitionError when it cannot be read."""
    try:
        data = read_regular(path)
    except RefusedFile as err:
        raise ExerciseDefinitionError(f"{path}: {err}") from None
    key = hashlib.sha256(str(path).encode() + b"\0" + data).hexdigest()
    if key not in _READ:
        _READ[key] = Definition(Path(path), data)
    return _READ[key]
