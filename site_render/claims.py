"""Claims as predicates. A sentence of the prose that says something qualitative about a
measurement ("collapses to the centre", "a sharp drop") carries a marker `{{claim: ID}}`; the
claim ID is declared in chapter.toml `[claims.ID]` with `holds`, a list of predicates over the
figure data, for example

    holds = ["ring.seeds.*.regression.mean_radius < 0.2",
             "pusht.seeds.*.steps_100.success_ci95.0 > pusht.seeds.*.untrained.success_ci95.1"]

A predicate is two arithmetic expressions (numbers, figure paths, + - * /, parentheses) joined
by one of < <= > >= == !=. A path is a dotted walk into a figure file (list items by index);
`*` stands for every key of the collection it sits in, and all `*` of one predicate move
together, so the second example compares trained and untrained *at the same seed*, for every
seed. `check` evaluates every predicate and names the sentence of each false one.

Also here: the sentence splitter the prose checks share, and the check that a sentence's
step-count words agree with the `steps_N` figures it quotes."""

from __future__ import annotations

import dataclasses
import math
import re

from markdown_it.token import Token

from site_render.prose import Problem, resolve_ref, walk

CLAIM = re.compile(r"\{\{\s*claim:\s*([a-z0-9_]+)\s*\}\}")
_TOKEN = re.compile(r"\s*(?:(?P<num>\d+(?:\.\d+)?(?:e-?\d+)?)|(?P<path>[a-z][a-z0-9_]*"
                    r"(?:\.(?:[a-z0-9_]+|\*))+)|(?P<op><=|>=|==|!=|[<>+\-*/()]))")
COMPARISONS = {"<": lambda a, b: a < b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,
               ">=": lambda a, b: a >= b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}


class PredicateError(ValueError):
    pass


# ---------------------------------------------------------------- predicates
@dataclasses.dataclass
class Predicate:
    text: str
    left: tuple
    op: str
    right: tuple

    @property
    def paths(self) -> list[str]:
        out: list[str] = []

        def collect(node):
            if node[0] == "path":
                out.append(node[1])
            elif node[0] in ("+", "-", "*", "/"):
                collect(node[1])
                collect(node[2])
            elif node[0] == "neg":
                collect(node[1])
        collect(self.left)
        collect(self.right)
        return out


def parse_predicate(text: str) -> Predicate:
    tokens, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        match = _TOKEN.match(text, pos)
        if not match:
            raise PredicateError(f"cannot read {text[pos:].strip()[:20]!r} in predicate {text!r}")
        kind = match.lastgroup
        tokens.append((kind, match.group(kind)))
        pos = match.end()
    index = 0

    def peek():
        return tokens[index] if index < len(tokens) else (None, None)

    def take():
        nonlocal index
        index += 1
        return tokens[index - 1]

    def factor():
        kind, value = peek()
        if kind == "num":
            take()
            return ("num", float(value))
        if kind == "path":
            take()
            return ("path", value)
        if value == "-":
            take()
            return ("neg", factor())
        if value == "(":
            take()
            inner = expression()
            if peek()[1] != ")":
                raise PredicateError(f"missing ')' in predicate {text!r}")
            take()
            return inner
        raise PredicateError(f"expected a number, a figure path or '(' in predicate {text!r}, "
                             f"got {value or 'the end'!r}")

    def term():
        node = factor()
        while peek()[1] in ("*", "/"):
            node = (take()[1], node, factor())
        return node

    def expression():
        node = term()
        while peek()[1] in ("+", "-"):
            node = (take()[1], node, term())
        return node

    left = expression()
    op = peek()[1]
    if op not in COMPARISONS:
        raise PredicateError(f"predicate {text!r} needs one comparison (<, <=, >, >=, ==, !=)")
    take()
    right = expression()
    if index != len(tokens):
        raise PredicateError(f"unexpected {tokens[index][1]!r} in predicate {text!r} "
                             "(one comparison per predicate; list several instead)")
    return Predicate(text, left, op, right)


def _walk_path(path: str, figures: dict, binding: str | None):
    parts = path.split(".")
    if parts[0] not in figures:
        raise PredicateError(f"{path}: no figure {parts[0]!r} (known: {', '.join(figures)})")
    node = figures[parts[0]]
    for i, key in enumerate(parts[1:], start=1):
        if key == "*":
            key = binding
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        elif isinstance(node, dict) and key in node:
            node = node[key]
        else:
            where = ".".join(parts[:i + 1]).replace("*", str(binding))
            raise PredicateError(f"{where} is not in the figure data")
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise PredicateError(f"{path} is a {type(node).__name__}, not a number")
    return node


def _wildcard_keys(path: str, figures: dict) -> list[str]:
    parts = path.split(".")
    node = figures.get(parts[0])
    for key in parts[1:]:
        if key == "*":
            if isinstance(node, dict):
                return list(node)
            if isinstance(node, list):
                return [str(i) for i in range(len(node))]
            raise PredicateError(f"{path}: '*' stands on a {type(node).__name__}, not a "
                                 "collection")
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        elif isinstance(node, dict) and key in node:
            node = node[key]
        else:
            raise PredicateError(f"{path}: {key!r} is not in the figure data")
    return []


def _value(node, figures, binding):
    kind = node[0]
    if kind == "num":
        return node[1]
    if kind == "path":
        return _walk_path(node[1], figures, binding)
    if kind == "neg":
        return -_value(node[1], figures, binding)
    a, b = _value(node[1], figures, binding), _value(node[2], figures, binding)
    if kind == "/" and b == 0:
        raise PredicateError("division by zero")
    return {"+": a + b, "-": a - b, "*": a * b, "/": a / b if b else math.nan}[kind]


def _show(node, figures, binding) -> str:
    try:
        value = _value(node, figures, binding)
    except PredicateError:
        return "?"
    return f"{value:g}"


def evaluate(predicate: Predicate, figures: dict) -> list[str]:
    """Empty when the predicate holds at every binding of `*`; otherwise one line per failing
    binding, with the values compared."""
    wild = [p for p in predicate.paths if "*" in p]
    keys: list[str | None] = [None]
    if wild:
        keys = _wildcard_keys(wild[0], figures)
        if not keys:
            raise PredicateError(f"{wild[0]}: '*' matches nothing")
    failures = []
    for key in keys:
        left = _value(predicate.left, figures, key)
        right = _value(predicate.right, figures, key)
        if not COMPARISONS[predicate.op](left, right):
            shown = predicate.text.replace("*", key) if key is not None else predicate.text
            failures.append(f"{shown} is false ({_show(predicate.left, figures, key)} "
                            f"{predicate.op} {_show(predicate.right, figures, key)})")
    return failures


# ---------------------------------------------------------------- sentences
@dataclasses.dataclass
class Sentence:
    line: int
    text: str                 # the sentence as a reader sees it, references shown as {…}
    refs: list[str]           # figure references (raw `{{ … }}`)
    claims: list[str]         # claim ids bound to this sentence
    words: str = ""           # only the prose words (no math, code or references)

    def add(self, text: str, words: bool, line: int) -> None:
        if not self.text.strip() and text.strip():
            self.line = line  # a sentence starts where its first word is
        self.text += text
        if words:
            self.words += text


_END = re.compile(r"[.!?](?=\s|$)")


def sentences(tokens: list[Token]) -> list[Sentence]:
    """Every sentence of every paragraph, list item, table cell and heading of the prose."""
    out: list[Sentence] = []
    for item in walk(tokens):
        token = item.token
        if token.type != "inline" or not token.children:
            continue
        current: Sentence | None = None
        base = item.line

        def start(line):
            return Sentence(line, "", [], [])
        breaks = 0
        for child in token.children:
            if child.type in ("softbreak", "hardbreak"):
                breaks += 1
            line = base + (child.meta.get("offset", breaks) if child.meta else breaks)
            if current is None:
                current = start(line)
            if child.type == "text":
                pos = 0
                for match in _END.finditer(child.content):
                    current.add(child.content[pos:match.end()], True, line)
                    out.append(current)
                    current, pos = start(line), match.end()
                current.add(child.content[pos:], True, line)
            elif child.type in ("softbreak", "hardbreak"):
                current.add(" ", True, line)
            elif child.type == "figure_ref":
                claim = CLAIM.fullmatch(child.content.strip())
                if claim and not current.text.strip() and out and out[-1].line >= base:
                    out[-1].claims.append(claim.group(1))  # right after a full stop: that one
                elif claim:
                    current.claims.append(claim.group(1))
                else:
                    current.refs.append(child.content)
                    shown = child.content.strip("{} ").split("|")[0].strip()
                    current.add("{" + shown + "}", False, line)
            elif child.type == "code_inline":
                current.add(f"`{child.content}`", False, line)
            elif child.type == "math_inline":
                current.add(f"${child.content}$", False, line)
        if current is not None and (current.text.strip() or current.claims):
            out.append(current)
    for s in out:
        s.text = " ".join(s.text.split())
    return out


def quote(sentence: Sentence, limit: int = 110) -> str:
    text = sentence.text
    return repr(text if len(text) <= limit else text[:limit - 1] + "\u2026")


# ---------------------------------------------------------------- the checks
def check_claims(meta: dict, tokens: list[Token], figures: dict, prose_rel: str,
                 toml_text: str) -> list[Problem]:
    declared = meta.get("claims", {})
    problems: list[Problem] = []
    toml_rel = "chapter/chapter.toml"

    def toml_line(claim_id: str) -> int:
        for number, line in enumerate(toml_text.splitlines(), start=1):
            if re.match(rf"\s*\[claims\.{re.escape(claim_id)}\]\s*$", line):
                return number
        return 0
    if not isinstance(declared, dict):
        return [Problem(toml_rel, 0, "[claims] must be a table of [claims.ID] tables")]
    parsed: dict[str, list[Predicate]] = {}
    for claim_id, spec in declared.items():
        holds = spec.get("holds") if isinstance(spec, dict) else None
        if not isinstance(holds, list) or not holds or \
                not all(isinstance(h, str) for h in holds):
            problems.append(Problem(toml_rel, toml_line(claim_id), (
                f"claim {claim_id!r}: `holds` must be a non-empty list of predicates")))
            continue
        try:
            parsed[claim_id] = [parse_predicate(h) for h in holds]
        except PredicateError as err:
            problems.append(Problem(toml_rel, toml_line(claim_id), f"claim {claim_id!r}: {err}"))
    used: set[str] = set()
    for sentence in sentences(tokens):
        for claim_id in sentence.claims:
            used.add(claim_id)
            if claim_id not in declared:
                problems.append(Problem(prose_rel, sentence.line, (
                    f"claim {claim_id!r} is not declared in chapter.toml (declared: "
                    f"{', '.join(sorted(declared)) or 'none'}): sentence {quote(sentence)}")))
                continue
            for predicate in parsed.get(claim_id, []):
                try:
                    failures = evaluate(predicate, figures)
                except PredicateError as err:
                    problems.append(Problem(prose_rel, sentence.line, (
                        f"claim {claim_id!r} cannot be evaluated: {err}: sentence "
                        f"{quote(sentence)}")))
                    continue
                if failures:
                    more = f" (and {len(failures) - 2} more)" if len(failures) > 2 else ""
                    problems.append(Problem(prose_rel, sentence.line, (
                        f"claim {claim_id!r} is false: {'; '.join(failures[:2])}{more}. The "
                        f"sentence {quote(sentence)} says otherwise: fix the sentence (or the "
                        "predicate, if it misstates the sentence) from the measurements")))
    for claim_id in declared:
        if claim_id not in used:
            problems.append(Problem(toml_rel, toml_line(claim_id), (
                f"claim {claim_id!r} is bound to no sentence: mark one with "
                f"{{{{claim: {claim_id}}}}} or remove the claim")))
    phrases = [p.lower() for p in meta.get("prose", {}).get("qualitative", [])]
    for sentence in sentences(tokens):
        words = sentence.words.lower()
        hit = next((p for p in phrases if re.search(rf"(?<!\w){re.escape(p)}", words)), None)
        if hit and not sentence.claims:
            problems.append(Problem(prose_rel, sentence.line, (
                f"{hit!r} states a measured outcome, but the sentence binds no predicate: add "
                "{{claim: ID}} with a [claims.ID] in chapter.toml, or reword it: "
                f"sentence {quote(sentence)}")))
    return problems


NUMBER_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "ten": 10, "fifty": 50,
                "hundred": 100, "a hundred": 100, "one hundred": 100}
STATED_STEPS = re.compile(r"(?<![\w.])(\d+|a hundred|one hundred|one|two|three|four|five|ten|"
                          r"fifty|hundred)(?:\s+|-)(?:denoising\s+)?steps?\b", re.IGNORECASE)
FULL_BUDGET = re.compile(r"\bfull\s+(?:step\s+)?(?:budget|schedule|step count)\b", re.IGNORECASE)
STEPS_PATH = re.compile(r"(?:^|\.)steps_(\d+)(?:\.|$)")


def check_step_words(tokens: list[Token], figures: dict, prose_rel: str,
                     full_steps: int | None) -> list[Problem]:
    """A sentence that names step counts ("two steps", "{{ ….denoising_steps }} steps", "the
    full budget") may quote only `steps_N` figures for those counts."""
    problems = []
    for sentence in sentences(tokens):
        stated = set()
        for match in STATED_STEPS.finditer(sentence.words):
            word = match.group(1).lower()
            stated.add(int(word) if word.isdigit() else NUMBER_WORDS[word])
        if full_steps is not None and FULL_BUDGET.search(sentence.words):
            stated.add(full_steps)
        quoted = []
        for raw in sentence.refs:
            try:
                value, _ = resolve_ref(raw, figures)
            except ValueError:
                continue  # reported by scan_prose
            path = raw.strip("{} ").split("|")[0].strip()
            if path.endswith(".denoising_steps"):
                stated.add(int(value))
            quoted += [(path, int(n)) for n in STEPS_PATH.findall(path)]
        if not stated:
            continue
        for path, steps in quoted:
            if steps not in stated:
                counts = ", ".join(str(s) for s in sorted(stated))
                problems.append(Problem(prose_rel, sentence.line, (
                    f"{path} is the {steps}-step figure, but the sentence speaks of {counts} "
                    f"step(s): sentence {quote(sentence)}")))
    return problems
