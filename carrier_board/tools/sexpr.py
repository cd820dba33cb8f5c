"""A small S-expression reader/writer for KiCad files (our own code).

KiCad's file formats are S-expressions: lists of symbols, numbers and quoted strings.
`parse` returns nested Python lists; quoted strings come back as `Q` (a str subclass) so
that `dump` can write them quoted again, bare atoms as plain `str`.
"""

from __future__ import annotations

import re

__all__ = ["Q", "parse", "dump", "find", "find_all", "value"]


class Q(str):
    """A quoted string atom."""


_TOKEN = re.compile(r'\s*(?:(\()|(\))|"((?:[^"\\]|\\.)*)"|([^\s()"]+))', re.S)


def parse(text: str) -> list:
    """Parse one S-expression (the whole file) into nested lists."""
    stack: list[list] = [[]]
    pos = 0
    n = len(text)
    while pos < n:
        m = _TOKEN.match(text, pos)
        if not m:
            if text[pos:].strip() == "":
                break
            raise ValueError(f"bad s-expression near offset {pos}: {text[pos:pos + 40]!r}")
        pos = m.end()
        if m.group(1):
            stack.append([])
        elif m.group(2):
            done = stack.pop()
            stack[-1].append(done)
        elif m.group(3) is not None:
            stack[-1].append(Q(m.group(3).replace('\\"', '"').replace("\\\\", "\\")))
        else:
            stack[-1].append(m.group(4))
    if len(stack) != 1 or len(stack[0]) != 1:
        raise ValueError("unbalanced s-expression")
    return stack[0][0]


def _atom(a) -> str:
    if isinstance(a, Q):
        return '"' + a.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(a, bool):
        return "yes" if a else "no"
    if isinstance(a, float):
        s = f"{a:.4f}".rstrip("0").rstrip(".")
        return "0" if s in ("-0", "") else s
    return str(a)


def dump(expr, indent: int = 0) -> str:
    """Write nested lists in KiCad's style: one list per line when it holds lists."""
    if not isinstance(expr, list):
        return _atom(expr)
    has_sub = any(isinstance(e, list) for e in expr)
    if not has_sub:
        return "(" + " ".join(_atom(e) for e in expr) + ")"
    tabs = "\t" * (indent + 1)
    head = []
    rest = []
    for i, e in enumerate(expr):
        if isinstance(e, list) or rest:
            rest = expr[i:]
            break
        head.append(_atom(e))
    out = "(" + " ".join(head)
    for e in rest:
        out += "\n" + tabs + dump(e, indent + 1)
    out += "\n" + "\t" * indent + ")"
    return out


def find(expr: list, key: str):
    """First child list whose head is `key`, or None."""
    for e in expr:
        if isinstance(e, list) and e and e[0] == key:
            return e
    return None


def find_all(expr: list, key: str) -> list:
    return [e for e in expr if isinstance(e, list) and e and e[0] == key]


def value(expr: list, key: str, default=None):
    e = find(expr, key)
    return e[1] if e is not None and len(e) > 1 else default
