"""Every public IPPC 2006/2008 problem grounds, in seconds at most (the target is 1 s, measured by
``bench/grounding.py``; the limit here only catches blow-ups, such as a quantified effect expanded
over every combination of its variables)."""

from __future__ import annotations

import time

import pytest

from common.grounding import ground
from common.ppddl import load
from tests.test_ppddl_benchmark_files import _problem_sets

LIMIT_S = 10.0


@pytest.mark.slow
def test_every_benchmark_problem_grounds_within_seconds():
    slow = {}
    for files, name in _problem_sets():
        start = time.perf_counter()
        task = ground(load(files))
        elapsed = time.perf_counter() - start
        assert task.atoms, name
        if elapsed > LIMIT_S:
            slow[name] = round(elapsed, 1)
    assert not slow
