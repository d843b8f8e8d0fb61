"""Text from users' files and arguments, made safe to print in a one-line message."""

from __future__ import annotations

import unicodedata


def printable(text: str) -> str:
    """``text`` with control characters (a NUL, a line break) and undecodable bytes (read
    with ``errors="surrogateescape"``) written as ``\\xNN`` escapes, so a message stays one
    line and shows what the file holds."""
    out = []
    for ch in text:
        code = ord(ch)
        if 0xDC80 <= code <= 0xDCFF:  # a byte that was not UTF-8
            out.append(f"\\x{code - 0xDC00:02x}")
        elif unicodedata.category(ch) in ("Cc", "Cs") and ch != "\t":
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}")
        else:
            out.append(ch)
    return "".join(out)
