"""Writing result files safely: checked before the work that produces them, written atomically.

A user's ``--out`` path is checked first (:func:`output_problem`), so that a long solve is never
lost to a typo at its end, and written through a temporary file in the same directory that
replaces the target only once it is whole (:func:`write_atomically`): a reader never sees half
a file, and a failed write leaves what was there.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def output_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be written as a result file (``None``: it can): it must be a
    regular file or not exist yet, in a directory that exists and takes new files."""
    target = Path(path)
    if target.exists():
        if target.is_dir():
            return "is a directory"
        if not target.is_file():
            return "is not a regular file"
        if not os.access(target, os.W_OK):
            return "is not writable"
    directory = target.parent
    if not directory.exists():
        return f"there is no directory {directory}"
    if not directory.is_dir():
        return f"{directory} is not a directory"
    try:  # the real test: permissions, read-only file systems, quotas
        with tempfile.NamedTemporaryFile(dir=directory, prefix=f".{target.name}.", suffix=".probe"):
            pass
    except OSError as exc:
        return f"cannot create files in {directory} ({exc.strerror or exc})"
    return None


def write_atomically(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in its directory, then rename it
    over ``path`` (``OSError`` if that fails; ``path`` is then as it was)."""
    target = Path(path)
    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                         suffix=".part")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
