"""A refiner library for fault tests: the toy domain of ``tests.coordinator.toy`` refined the
fake way (the successor of each outcome is its effect applied to the state's ``atoms`` flag),
except for the schemas ``params["faults"]`` names, whose refinement does what a broken native
library would: ``crash`` (a segmentation fault), ``abort`` (SIGABRT) or ``hang`` (a native call
that never returns). Workers load it through ``STAMP_REFINERS=faulty=tests.faulty_refiners:
make_refiners``."""

from __future__ import annotations

import ctypes
import os
import signal
from collections.abc import Mapping
from typing import Any

from common.refinement import Segment
from tests.coordinator.toy import atoms_of, state_of
from workers.refiner import ActionRefiner, concretization


def _fault(kind: str) -> None:
    if kind == "crash":
        os.kill(os.getpid(), signal.SIGSEGV)
    elif kind == "abort":
        os.abort()
    elif kind == "hang":
        ctypes.CDLL(None).sleep(3600)  # native: no Python signal handler runs meanwhile
    raise ValueError(f"unknown fault {kind!r}")


def make_refiners(world: Any, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    faults = dict(params.get("faults", {}))

    def generate(state, action, outcomes, ctx):
        if action.schema in faults:
            _fault(faults[action.schema])
        atoms = atoms_of(state)
        successors = {o.name: state_of(o.effect.apply(atoms)) for o in outcomes}
        q = tuple(state.robot.joints)
        yield concretization(action, (), (Segment((q, q)),), successors, outcomes)

    return {schema: ActionRefiner(schema, generate) for schema in ("move", "crawl", "toss",
                                                                    "flip")}
