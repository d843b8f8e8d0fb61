"""Shared test fixtures: where the public PPDDL benchmark files are, and small-file helpers."""

from __future__ import annotations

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


@pytest.fixture
def write_pddl(tmp_path):
    """Write PDDL text to a file in a temporary folder and return its path."""

    def write(name: str, text: str) -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write
