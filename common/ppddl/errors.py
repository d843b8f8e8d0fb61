"""The one error type of the PPDDL front end: a message tied to a place in a file."""

from __future__ import annotations

from dataclasses import dataclass

from common.text import printable


@dataclass(frozen=True)
class SourceLocation:
    """Where a token or expression starts: file path, 1-based line and column."""

    path: str
    line: int
    column: int

    def __str__(self) -> str:
        return f"{printable(self.path)}:{self.line}:{self.column}"


class PPDDLError(Exception):
    """A PPDDL file is malformed or uses something the front end does not support.

    ``str(error)`` reads ``PATH:LINE:COL: error: MESSAGE``, the form compilers use, so editors and
    users can jump to the place; what the message quotes from the file is escaped to one
    printable line (:func:`common.text.printable`).
    """

    def __init__(self, message: str, location: SourceLocation | None = None) -> None:
        message = printable(message)
        super().__init__(message)
        self.message = message
        self.location = location

    def __str__(self) -> str:
        if self.location is None:
            return f"error: {self.message}"
        return f"{self.location}: error: {self.message}"
