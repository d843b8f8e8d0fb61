"""OMPL process hygiene: no nanobind leak report at exit, silencer for code that does leak."""

from __future__ import annotations

import subprocess
import sys
import textwrap

PLAN = """
from workers.motion import plan_motion
wall = lambda q: not (0.45 <= q[0] <= 0.55 and q[1] < 0.8)
result = plan_motion((0.1, 0.1), (0.9, 0.1), wall, ((0, 1), (0, 1)), max_time=2.0, seed=1,
                     via_tries=0)
assert result.solved and result.planner == "RRTConnect"
"""

# A Python subclass of an OMPL type owned by a C++ object and kept in a global: leaks at exit.
LEAK = """
import ompl.base as ob
space = ob.RealVectorStateSpace(2)
si = ob.SpaceInformation(space)
class Validator(ob.MotionValidator):
    def checkMotion(self, a, b, *rest):
        return True
validator = Validator(si)
si.setMotionValidator(validator)
"""


def _stderr(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


def test_planning_leaks_nothing_at_exit():
    assert "nanobind" not in _stderr(PLAN)


def test_silencer_hides_a_leak_report():
    assert "nanobind: leaked" in _stderr(LEAK)  # the failure mode is real...
    silenced = "from workers.ompl_support import silence_exit_leak_report\n"
    silenced += "silence_exit_leak_report()\n" + LEAK
    assert "nanobind" not in _stderr(silenced)  # ...and the silencer removes it
