"""Import PyBullet without its banner: the C library prints "pybullet build time: ..." on file
descriptor 2 at import, which is noise in a worker's log and in the output of ``stamp validate``
and ``stamp render``."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_stderr() -> Iterator[None]:
    """Point file descriptor 2 at /dev/null for the duration (C-level prints included)."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def import_pybullet() -> None:
    """Import ``pybullet`` (once per process) with its banner silenced; ``ImportError`` when it
    is not installed."""
    if "pybullet" in sys.modules:
        return
    with quiet_stderr():
        import pybullet  # noqa: F401
