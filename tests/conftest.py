"""Shared test fixtures: where the public PPDDL benchmark files are, and small-file helpers."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"


def shared_path(*parts: str) -> Path:
    """A path under ``../shared``; skip when it is absent, but fail under CI=true (never skip there)."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        message = f"{path} is not here (the shared benchmark files live beside the repository)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(autouse=True)
def solver_budget(monkeypatch):
    """Every SSP solve a test makes, directly or through the coordinator, has a budget: a solve
    without one fails at once, so that a solver that loops fails in seconds instead of hanging
    the run."""
    from coordinator.ssp.lao import LAOStar

    unbounded = LAOStar.solve

    def solve(self, state, max_time=math.inf):
        if not math.isfinite(max_time):
            raise AssertionError("an SSP solve without a budget (max_time) in a test")
        return unbounded(self, state, max_time=max_time)

    monkeypatch.setattr(LAOStar, "solve", solve)


@pytest.fixture
def write_pddl(tmp_path):
    """Write PDDL text to a file in a temporary folder and return its path."""

    def write(name: str, text: str) -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write
