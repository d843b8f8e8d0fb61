"""The exit codes of ``stamp`` (the design's contracts): what a solve's status means to a shell.

``stamp solve`` and ``stamp watch`` (which follows a solve on a server) exit with the code of
the solve's final status.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_INFEASIBLE = 1
EXIT_BAD_INPUT = 2
EXIT_TIMEOUT = 3
EXIT_FAILED = 4
"""The solve failed with an error of the domain or the solver (its message on stderr)."""
EXIT_UNAVAILABLE = 5
"""A client command could not reach the server, or the server answered with an error."""
EXIT_CANCELLED = 130
"""Cancelled (Ctrl-C, or ``DELETE`` on the server), as a shell reports SIGINT."""

EXIT_OF_STATUS = {"solved": EXIT_OK, "partial": EXIT_OK, "infeasible": EXIT_INFEASIBLE,
                  "timeout": EXIT_TIMEOUT, "failed": EXIT_FAILED, "cancelled": EXIT_CANCELLED}
