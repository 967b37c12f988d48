"""Reading what a language model wrote: PDDL, JSON, Python functions and plans, found in
code fences or in the prose around them."""

from __future__ import annotations

import ast
import json
import re
from typing import Any

from climb_core.errors import ClimbError
from climb_core.types import GroundAction, Plan


class ReplyError(ClimbError):
    """A model's reply does not contain what was asked for; the message says what is
    missing so that it can be sent back to the model."""


# The info string after the opening fence holds no backtick (as in CommonMark); that also
# keeps the search linear on a reply made of thousands of unclosed fences.
_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+-]*)[^\n`]*\n(.*?)```", re.DOTALL)


def code_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, content)`` of every fenced code block, in order."""
    return [(lang.lower(), body) for lang, body in _FENCE.findall(text)]


def _balanced_from(text: str, start: int) -> str | None:
    depth, i = 0, start
    while i < len(text):
        ch = text[i]
        if ch == ";":  # a PDDL comment may hold parentheses: skip to the end of its line
            nl = text.find("\n", i)
            if nl == -1:
                return None
            i = nl
        elif ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth == 0:
                return text[start : i + 1]
        i += 1
    return None


def find_pddl(text: str, kind: str) -> str | None:
    """The first ``(define (domain ...))`` or ``(define (problem ...))`` in ``text``."""
    pattern = re.compile(r"\(\s*define\s*\(\s*" + kind + r"\b", re.IGNORECASE)
    for source in [body for _, body in code_blocks(text)] + [text]:
        match = pattern.search(source)
        if match:
            found = _balanced_from(source, match.start())
            if found:
                return found.strip() + "\n"
            return source[match.start() :].strip() + "\n"  # unbalanced: let the checks say where
    return None


def require_pddl(text: str, kind: str) -> str:
    """Like :func:`find_pddl`, or a :class:`ReplyError` saying what was expected."""
    found = find_pddl(text, kind)
    if found is None:
        raise ReplyError(f"the reply has no PDDL {kind}: expected a block starting with '(define ({kind} NAME)'")
    return found


def find_json(text: str) -> Any:
    """The first JSON value in a ```json block, else the first parseable ``[...]`` or
    ``{...}`` in the text; ``None`` when there is none."""
    candidates = [body for lang, body in code_blocks(text) if lang in ("json", "")]
    for body in candidates:
        try:
            return json.loads(body)
        except (ValueError, RecursionError):  # RecursionError: brackets nested thousands deep
            continue
    decoder = json.JSONDecoder()
    tries = 0
    for i, ch in enumerate(text):
        if ch in "[{":
            try:
                value, _ = decoder.raw_decode(text, i)
                return value
            except (ValueError, RecursionError):
                tries += 1
                if tries >= _MAX_JSON_STARTS:  # each try may read to the end: keep it linear-ish
                    return None
                continue
    return None


#: How many ``[``/``{`` outside fences :func:`find_json` tries to read JSON from.
_MAX_JSON_STARTS = 200


def python_functions(text: str) -> dict[str, str]:
    """Top-level ``def`` functions in the reply, by name, as source text.

    Code is read with ``ast`` only; nothing is executed here.
    """
    sources = [body for lang, body in code_blocks(text) if lang in ("python", "py", "")] or [text]
    found: dict[str, str] = {}
    for source in sources:
        try:
            tree = ast.parse(source)
        except (SyntaxError, ValueError, MemoryError, RecursionError):
            # (ValueError: null bytes; MemoryError/RecursionError: nesting too deep for the parser.)
            # Keep the raw text of each def so the sandbox's check can name the line.
            for match in re.finditer(r"^def\s+([A-Za-z_]\w*)\s*\(.*?(?=^def\s|\Z)", source, re.DOTALL | re.MULTILINE):
                found.setdefault(match.group(1), match.group(0).rstrip() + "\n")
            continue
        lines = source.splitlines()
        imports = [ast.get_source_segment(source, n) for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                body = "\n".join(lines[node.lineno - 1 - len(node.decorator_list) : node.end_lineno])
                prefix = "\n".join(i for i in imports if i)
                found[node.name] = (prefix + "\n" if prefix else "") + body + "\n"
    return found


_ACTION_LINE = re.compile(r"^\s*(?:\d+[.):]\s*|[-*]\s*)?(\(?\s*[A-Za-z][\w-]*(?:[\s,(]+[\w-]+)*\s*\)?)\s*$")


def find_plan(text: str) -> Plan:
    """A plan written as one action per line: ``(stack b1 b2)``, ``stack(b1, b2)`` or
    ``1. stack b1 b2``; a ```plan or ```pddl block is preferred when there is one."""
    blocks = [body for lang, body in code_blocks(text)]
    source = blocks[0] if blocks else text
    actions = []
    for raw in source.splitlines():
        line = raw.split(";")[0].strip()
        if not line:
            continue
        match = _ACTION_LINE.match(line)
        if match and ("(" in line or len(line.split()) >= 1):
            try:
                actions.append(GroundAction.parse(match.group(1)))
            except ValueError:
                continue
    if not actions:
        raise ReplyError("the reply has no plan: expected one action per line, e.g. (pickup b1)")
    return Plan(tuple(actions))
