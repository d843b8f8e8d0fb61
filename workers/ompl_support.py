"""The one place that imports OMPL: log level, per-call re-seeding, exit-time noise.

- OMPL prints through its own C++ output handler (the bindings cannot route it to Python
  ``logging``: ``OutputHandler`` has no Python constructor). Importing this module sets OMPL's
  level to errors only (``LOG_ERROR``: no per-call "Info: RRTConnect: ..." lines);
  :func:`set_ompl_log_level` changes it.
- :func:`reseed` re-seeds OMPL's process-wide seed generator (see :mod:`workers.motion`).
- At interpreter exit nanobind reports "nanobind: leaked N instances" for OMPL objects still
  alive then, e.g. a Python subclass of an OMPL type kept in a module global while a C++ object
  owns it too. It is harmless (the process is ending) but reaches users' terminals, and the
  bindings do not expose ``nanobind.set_leak_warnings``. :mod:`workers.motion` keeps every OMPL
  object local to one call, so it leaks nothing (tested). Entry points that want a guarantee
  anyway (the worker process) call :func:`silence_exit_leak_report`: an ``atexit`` hook that
  collects garbage and points the process's stderr at ``/dev/null`` for the rest of shutdown.
  Register it first thing: ``atexit`` runs handlers last-in-first-out, so handlers registered
  later still run (and print) before it; only output written after it is lost.
"""

from __future__ import annotations

import atexit
import gc
import os
import sys

import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

__all__ = ["ob", "og", "ou", "reseed", "set_ompl_log_level", "silence_exit_leak_report"]

_LEVELS = {
    "debug": ou.LOG_DEBUG,
    "info": ou.LOG_INFO,
    "warn": ou.LOG_WARN,
    "error": ou.LOG_ERROR,
    "none": ou.LOG_NONE,
}


def set_ompl_log_level(level: str) -> None:
    """Set OMPL's own log level: ``debug``, ``info``, ``warn``, ``error`` or ``none``."""
    ou.setLogLevel(_LEVELS[level])


def reseed(seed: int) -> None:
    """Re-seed OMPL's seed generator so that RNGs created from now on derive from ``seed``.

    OMPL logs "Random number generation already started" when this happens after its first RNG
    exists, yet does re-seed; the message is silenced. Seeds are mapped into OMPL's positive range.
    """
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)
    finally:
        ou.setLogLevel(level)


_silenced = False


def _quiet_shutdown() -> None:
    gc.collect()
    try:
        sys.stderr.flush()
        sys.stdout.flush()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
    except (OSError, ValueError):
        pass


def silence_exit_leak_report() -> None:
    """Keep nanobind's exit-time leak report off stderr (idempotent; see module docstring)."""
    global _silenced
    if _silenced:
        return
    _silenced = True
    atexit.register(_quiet_shutdown)


set_ompl_log_level("error")
