"""PPDDL front end: read domain and problem files into a checked, lifted model.

``load(paths)`` is the entry point; every error is a ``PPDDLError`` naming file, line and column.
"""

from common.ppddl.errors import PPDDLError, SourceLocation
from common.ppddl.parser import ParsedFiles, load, load_texts

__all__ = ["PPDDLError", "ParsedFiles", "SourceLocation", "load", "load_texts"]
