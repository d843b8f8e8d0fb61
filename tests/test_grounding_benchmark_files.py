"""Every public IPPC 2006/2008 problem grounds without blowing up: grounding leaves effects and
the members of lazily grounded families uncompiled, and grounds a bounded number of actions
eagerly. (How long grounding takes, target 1 s a file, is measured by ``bench/grounding.py``.)"""

from __future__ import annotations

import pytest

from common.grounding import ground
from common.ppddl import load
from tests.test_ppddl_benchmark_files import _problem_sets

MAX_EAGER_ACTIONS = 100_000
"""Eagerly grounded actions allowed for one problem. The largest file grounds 28,084
(ippc2008 rectangle-tireworld and 2-tireworlds p15); expanding its effect-only parameters
eagerly would make 13 million (the ``common.grounding`` docstring)."""


@pytest.mark.slow
def test_every_benchmark_problem_grounds_without_compiling_what_is_lazy():
    """Blow-ups are work done at grounding time: an effect compiled for every action (sysAdmin's
    quantify over all 1,920 computers), a family's members made one by one, or an action schema
    expanded over every combination of its parameters. Each shows in a counter of the task."""
    eager_effects, made_members, too_many = {}, {}, {}
    for files, name in _problem_sets():
        task = ground(load(files))
        assert task.atoms, name
        if task._effects:
            eager_effects[name] = len(task._effects)
        if task.actions._made:
            made_members[name] = len(task.actions._made)
        if len(task.actions.eager) > MAX_EAGER_ACTIONS:
            too_many[name] = len(task.actions.eager)
    assert not eager_effects, "effects compiled while grounding"
    assert not made_members, "family members made while grounding"
    assert not too_many, f"more than {MAX_EAGER_ACTIONS} actions grounded eagerly"
