"""S-expression reader for PDDL text: nested lists of symbols, each with its source location.

PDDL is case-insensitive, so symbols are lower-cased here once; comments run from ``;`` to the end of
the line.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.ppddl.errors import PPDDLError, SourceLocation


@dataclass(frozen=True)
class Symbol:
    """An atom of the text (a name, variable, keyword or number), lower-cased."""

    text: str
    location: SourceLocation = field(compare=False)

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class SList:
    """A parenthesised list; ``location`` is that of its opening parenthesis."""

    items: tuple["SExpr", ...]
    location: SourceLocation = field(compare=False)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index):  # noqa: ANN001 - int or slice
        return self.items[index]

    def head(self) -> str | None:
        """The first item's text if it is a symbol (the list's keyword), else None."""
        if self.items and isinstance(self.items[0], Symbol):
            return self.items[0].text
        return None


SExpr = Symbol | SList

MAX_NESTING = 100
"""Deepest nesting of lists read (the IPPC 2006/2008 files nest 13 deep at most). The parser
and the grounder walk formulas recursively, so a deeper file is refused here, at the list
that goes too deep, rather than with a ``RecursionError`` later."""


def read_sexprs(text: str, path: str) -> list[SExpr]:
    """Read every top-level expression of ``text``; raise PPDDLError at unbalanced parentheses."""
    stack: list[tuple[SourceLocation, list[SExpr]]] = []
    top: list[SExpr] = []
    line, column = 1, 1
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == "\n":
            line, column = line + 1, 1
            i += 1
            continue
        if ch in " \t\r\f\v":
            i += 1
            column += 1
            continue
        if ch == ";":
            while i < n and text[i] != "\n":
                i += 1
            continue
        location = SourceLocation(path, line, column)
        if ch == "(":
            if len(stack) >= MAX_NESTING:
                raise PPDDLError(f"lists nested more than {MAX_NESTING} deep", location)
            stack.append((location, []))
            i += 1
            column += 1
            continue
        if ch == ")":
            if not stack:
                raise PPDDLError("unbalanced ')': no list is open here", location)
            start, items = stack.pop()
            node = SList(tuple(items), start)
            (stack[-1][1] if stack else top).append(node)
            i += 1
            column += 1
            continue
        j = i
        while j < n and text[j] not in " \t\r\n\f\v();":
            j += 1
        node = Symbol(text[i:j].lower(), location)
        (stack[-1][1] if stack else top).append(node)
        column += j - i
        i = j
    if stack:
        start, _ = stack[-1]
        raise PPDDLError("unbalanced '(': this list is never closed", start)
    return top
