"""What the domain tests share: a problem instance's ground task, as the coordinator grounds it,
a ground action as the refiners name it, the states a policy acts in, and the command line."""

from __future__ import annotations

import subprocess
import sys

from common.grounding import GroundTask
from common.problem import ProblemInstance
from common.refinement import ActionRef
from coordinator.abstract_model import AbstractModel


def task_of(instance: ProblemInstance) -> GroundTask:
    """The instance's ground task (open predicates kept as fluents), via the coordinator's own
    :class:`~coordinator.abstract_model.AbstractModel`."""
    return AbstractModel(instance).task


def action_ref(task: GroundTask, action: int) -> ActionRef:
    """Ground action ``action`` of ``task`` as an :class:`ActionRef`."""
    ground_action = task.actions[action]
    return ActionRef(ground_action.schema, ground_action.args)


def acting_states(task: GroundTask, result, state: int) -> list[int]:
    """Every state a solved policy (``result``, an SSP solve) acts in from ``state``, all
    outcomes followed (goal and dead-end states, where it has no action, left out)."""
    seen, stack, out = {state}, [state], []
    while stack:
        s = stack.pop()
        action = result.action_for(s)
        if action is None:
            continue
        out.append(s)
        for _, nxt in task.transition(action, s).successors:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return out


def stamp(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``stamp ARGS`` in a subprocess (the module, as the installed script runs it)."""
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True,
                          timeout=timeout)
