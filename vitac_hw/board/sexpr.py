"""A minimal reader for KiCad's s-expression files (netlists, boards, symbol libraries).

Why not a library: KiCad's format is a few lines to tokenize, and this module must stay
dependency-free, because the board generator loads it from Debian's Python (where
pcbnew lives) without importing the rest of the package.
"""

from __future__ import annotations

import re

_TOKEN = re.compile(r'\(|\)|"(?:[^"\\]|\\.)*"|[^\s()"]+')

SExpr = list  # nested lists of str


def parse(text: str) -> SExpr:
    """Parse one s-expression document into nested lists; quoted strings are unquoted."""
    stack: list[list] = [[]]
    for tok in _TOKEN.findall(text):
        if tok == "(":
            stack.append([])
        elif tok == ")":
            if len(stack) < 2:
                raise ValueError("unbalanced ')' in s-expression")
            done = stack.pop()
            stack[-1].append(done)
        elif tok.startswith('"'):
            stack[-1].append(re.sub(r"\\(.)", r"\1", tok[1:-1]))
        else:
            stack[-1].append(tok)
    if len(stack) != 1 or len(stack[0]) != 1:
        raise ValueError("unbalanced or empty s-expression")
    return stack[0][0]


def children(node: SExpr, head: str) -> list[SExpr]:
    """Direct children of ``node`` whose first element is ``head``."""
    return [c for c in node if isinstance(c, list) and c and c[0] == head]


def first(node: SExpr, head: str) -> SExpr | None:
    found = children(node, head)
    return found[0] if found else None


def value(node: SExpr, head: str, default: str = "") -> str:
    """The first atom after ``head`` in the first child named ``head``: value(comp, "ref") -> "U1"."""
    child = first(node, head)
    return child[1] if child is not None and len(child) > 1 and isinstance(child[1], str) else default
