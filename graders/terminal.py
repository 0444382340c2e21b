"""What the learner's commands print in a terminal: math as plain text, a reason shared by every
check said once, and a closed pipe that ends the command quietly.

The exercise files hold Markdown with `$...$` LaTeX, which the page typesets; a terminal shows
the same text, so `plain_math` turns the LaTeX into plain text (`\\bar\\alpha_t` -> `ᾱ_t`,
`\\frac{a}{b c}` -> `a/(b c)`, `\\sqrt{x}` -> `√x`). Only the terminal's copy changes: the
Gradescope JSON and the page keep the source text. Lines quoted from the learner's code (behind
`  | `) are left exactly as they came.
"""

from __future__ import annotations

import dataclasses
import os
import re
import select
import sys

from graders.results import ExerciseResult

# ---- LaTeX -> plain text ---------------------------------------------------------------------
SYMBOLS = {
    "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ε", "varepsilon": "ε",
    "zeta": "ζ", "eta": "η", "theta": "θ", "kappa": "κ", "lambda": "λ", "mu": "μ", "nu": "ν",
    "xi": "ξ", "pi": "π", "rho": "ρ", "sigma": "σ", "tau": "τ", "phi": "φ", "varphi": "φ",
    "chi": "χ", "psi": "ψ", "omega": "ω", "Gamma": "Γ", "Delta": "Δ", "Theta": "Θ",
    "Lambda": "Λ", "Sigma": "Σ", "Phi": "Φ", "Psi": "Ψ", "Omega": "Ω",
    "sum": "Σ", "prod": "Π", "infty": "∞", "cdot": "·", "times": "×", "pm": "±",
    "le": "≤", "leq": "≤", "ge": "≥", "geq": "≥", "ne": "≠", "neq": "≠", "approx": "≈",
    "sim": "~", "to": "→", "rightarrow": "→", "leftarrow": "←", "in": "∈", "mid": "|",
    "quad": "  ", "qquad": "    ", "ldots": "...", "dots": "...", "cdots": "...",
    "log": "log", "exp": "exp", "min": "min", "max": "max", "left": "", "right": "",
}
# a letter with a bar over it, as one character where Unicode has one (U+0304 otherwise)
BARRED = {"α": "ᾱ", "a": "ā", "e": "ē", "i": "ī", "o": "ō", "u": "ū", "x": "x̄", "y": "ȳ"}
TEXT_ARG = {"text", "mathrm", "mathbf", "mathit", "mathcal", "operatorname", "boldsymbol",
            "mathbb"}
SPACES = {",": " ", ";": " ", ":": " ", "!": "", " ": " ", "\\": " "}
# $$...$$ first, then $...$: the opening $ is followed and the closing one preceded by a
# non-space, and no digit follows it, so "$Z2R_ROOT" or "costs $5 and $6" stay as they are
_DISPLAY = re.compile(r"\$\$(.+?)\$\$", re.S)
_INLINE = re.compile(r"(?<![\\$])\$(?=[^\s$])([^$\n]*?[^\s\\$])\$(?![$\d])")
_QUOTED = re.compile(r"^\s*\| ")   # a line quoted from the learner's code or output


class _Reader:
    """A small recursive reader of the LaTeX the exercises use: commands, groups, sub- and
    superscripts. Anything it does not know comes out as its name, never as an error."""

    def __init__(self, text: str):
        self.text, self.i = text, 0

    def expression(self, closing: str = "") -> str:
        out = []
        while self.i < len(self.text) and self.text[self.i] != closing:
            out.append(self.atom())
        if closing and self.i < len(self.text):
            self.i += 1  # the closing brace
        return "".join(out)

    def argument(self) -> str:
        """One argument: a {group} or a single token (after spaces)."""
        while self.i < len(self.text) and self.text[self.i] == " ":
            self.i += 1
        if self.i >= len(self.text):
            return ""
        if self.text[self.i] == "{":
            self.i += 1
            return self.expression("}")
        return self.atom()

    def atom(self) -> str:
        ch = self.text[self.i]
        if ch == "{":
            self.i += 1
            return self.expression("}")
        if ch in "_^":
            self.i += 1
            return ch + _grouped(self.argument())
        if ch != "\\":
            self.i += 1
            return "" if ch == "}" else ch
        match = re.compile(r"\\([A-Za-z]+|.)").match(self.text, self.i)
        if match is None:  # a lone backslash at the end
            self.i += 1
            return ""
        self.i = match.end()
        name = match.group(1)
        if name in SPACES:
            return SPACES[name]
        if name == "frac":
            top, bottom = self.argument(), self.argument()
            return f"{_grouped(top)}/{_grouped(bottom)}"
        if name == "sqrt":
            return "√" + _grouped(self.argument())
        if name in ("bar", "overline"):
            inner = self.argument()
            return BARRED.get(inner, inner + "\u0304" if len(inner) == 1 else f"mean({inner})")
        if name in ("tilde", "widetilde"):
            inner = self.argument()
            return inner + "\u0303" if len(inner) == 1 else f"{inner}~"
        if name == "hat":
            inner = self.argument()
            return inner + "\u0302" if len(inner) == 1 else f"{inner}^"
        if name in TEXT_ARG:
            return self.argument()
        if name in ("{", "}", "|", "%", "$", "#", "&", "_"):
            return name
        return SYMBOLS.get(name, name)


def _grouped(text: str) -> str:
    """`text` alone when it reads as one unit (a symbol, a number, a subscripted symbol),
    else in parentheses: `x_(t-1)`, `√(1 - ᾱ_t)`, `(a b)/(c)`."""
    text = text.strip()
    if re.fullmatch(r"[\w\u0300-\u036f\u1f00-\u1fff√.]+(_(\w+|\([^()]*\)))?", text) or (
            text.startswith("(") and text.endswith(")") and _balanced(text[1:-1])):
        return text
    return f"({text})"


def _balanced(text: str) -> bool:
    depth = 0
    for ch in text:
        depth += (ch == "(") - (ch == ")")
        if depth < 0:
            return False
    return depth == 0


def latex_to_text(latex: str) -> str:
    """One LaTeX formula (what stands between the dollars) as plain text."""
    text = _Reader(latex.strip()).expression()
    # "\\," beside a space leaves two: one is enough (a \\qquad's four stay)
    return re.sub(r"(?<! ) {2,3}(?! )", " ", text).strip()


def plain_math(text: str) -> str:
    """`text` with every `$...$` and `$$...$$` formula as plain text, display formulas on a
    line of their own, indented; lines quoted from the learner's code are left alone."""
    if "$" not in text:
        return text
    lines, kept = text.split("\n"), []
    # quoted lines are set aside (a placeholder keeps their place), so no formula spans them
    marks = {}
    for n, line in enumerate(lines):
        if _QUOTED.match(line):
            marks[f"\x00{n}\x00"] = line
            kept.append(f"\x00{n}\x00")
        else:
            kept.append(line)
    joined = "\n".join(kept)
    joined = _DISPLAY.sub(lambda m: "\n    " + latex_to_text(m.group(1)) + "\n", joined)
    joined = _INLINE.sub(lambda m: latex_to_text(m.group(1)), joined)
    joined = re.sub(r"\n{3,}", "\n\n", joined)
    for mark, line in marks.items():
        joined = joined.replace(mark, line)
    return joined


# ---- one reason, said once ---------------------------------------------------------------------
# What a check's line says when it could not run at all (graders/properties/suite.py writes
# "<check title>: not run: <why>" into every check when the file cannot even be loaded).
_NOT_RUN = re.compile(r": (not run|not attempted|not counted): ")


def _entries(output: str) -> list[str]:
    """A test's output cut into its checks: a check starts at an unindented line; the
    indented lines after it (a quoted source line, a caret) belong to it."""
    entries: list[str] = []
    for line in output.split("\n"):
        if entries and (line.startswith(" ") or not line):
            entries[-1] += "\n" + line
        else:
            entries.append(line)
    return entries


def reason_once(result: ExerciseResult) -> ExerciseResult:
    """`result` for the terminal: when every check failed for one and the same reason (the
    file does not parse, it raises NotImplementedError on import), that reason is said once
    and each check line says only that it did not run. Other results come back unchanged."""
    failed = [t for t in result.tests if not t.passed and t.output.strip()]
    if not failed:
        return result
    reasons, split = set(), []
    for test in failed:
        parts = []
        for entry in _entries(test.output.rstrip()):
            found = _NOT_RUN.search(entry)
            if found is None:
                return result
            parts.append((entry[:found.start()], found.group(1)))
            reasons.add((found.group(1), entry[found.end():].strip()))
        split.append(parts)
    if len(reasons) != 1 or sum(len(p) for p in split) < 2:
        return result
    (word, reason), = reasons
    tests = list(result.tests)
    for test, parts in zip(failed, split, strict=True):
        shown = "\n".join(f"{title}: {word} (the reason is above)" for title, _ in parts)
        tests[tests.index(test)] = dataclasses.replace(test, output=shown)
    message = result.message
    if reason.split("\n")[0] not in message:
        message = f"Every check: {word}: {reason}\n\n{message}".rstrip()
    return dataclasses.replace(result, tests=tests, message=message)


def report_text(result: ExerciseResult) -> str:
    """The report as the terminal shows it: the reason once, math as plain text."""
    return plain_math(reason_once(result).report())


# ---- a closed pipe ---------------------------------------------------------------------------
def stdout_closed() -> bool:
    """True when the reader of standard output (or error) has gone away: `... | head` has
    read its lines and exited. A broken pipe to one of our own child processes leaves these
    open, and is then not mistaken for it."""
    for stream in (sys.stdout, sys.stderr):
        try:
            fd = stream.fileno()
        except (AttributeError, OSError, ValueError):
            continue
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        if any(events & (select.POLLERR | select.POLLHUP) for _, events in poll.poll(0)):
            return True
    return False


def end_quietly() -> None:
    """After the reader of our output went away: point stdout and stderr at /dev/null, so that
    Python's own flush at exit does not print a second BrokenPipeError about it."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            os.dup2(devnull, stream.fileno())
        except (AttributeError, OSError, ValueError):
            pass
    os.close(devnull)
