"""Concrete states: canonical form, stable digest, exact msgpack round trip."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.concrete_state import (
    JOINT_TOL,
    POSITION_TOL,
    QUAT_TOL,
    ConcreteState,
    HeldObject,
    Pose,
    RobotConfig,
    canonical_quaternion,
)


def _state(joints=(0.1, -0.2, 0.3), obj=(0.5, 0.1, 0.02), quat=(0.0, 0.0, 0.3826834, 0.9238795)):
    return ConcreteState.make(
        RobotConfig(joints),
        objects={"red": Pose(obj, quat), "blue": Pose((0.6, -0.1, 0.02))},
        held=HeldObject("green", Pose((0.0, 0.0, 0.05))),
        flags={"crushed": False, "charge": 3, "level": 0.5, "mode": "idle"},
    )


def test_equal_within_tolerance_means_equal_digest():
    # Values on the grid, perturbed by well under half a step, snap back to the same grid point.
    base = _state().canonical()
    nudged = _state(
        joints=tuple(v + 0.3 * JOINT_TOL for v in base.robot.joints),
        obj=tuple(v - 0.3 * POSITION_TOL for v in base.object_pose("red").position),
        quat=tuple(v + 0.2 * QUAT_TOL for v in base.object_pose("red").orientation),
    )
    assert nudged != base  # dataclass equality is exact...
    assert nudged.canonical_key() == base.canonical_key()  # ...the canonical form is not
    assert nudged.digest() == base.digest()
    assert nudged.canonical() == base.canonical()


def test_different_beyond_tolerance_means_different_digest():
    a = _state()
    b = _state(joints=(0.1 + 3 * JOINT_TOL, -0.2, 0.3))
    c = _state(obj=(0.5, 0.1 + 3 * POSITION_TOL, 0.02))
    assert len({a.digest(), b.digest(), c.digest()}) == 3


def test_quaternion_sign_and_scale_do_not_matter():
    q = (0.1, -0.2, 0.3, 0.9)
    neg = tuple(-v for v in q)
    scaled = tuple(2.5 * v for v in q)
    assert canonical_quaternion(q) == canonical_quaternion(neg) == canonical_quaternion(scaled)
    assert _state(quat=q).digest() == _state(quat=neg).digest()


def test_quaternion_with_zero_w_gets_a_fixed_sign():
    assert canonical_quaternion((0.0, -1.0, 0.0, 0.0)) == canonical_quaternion((0.0, 1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        canonical_quaternion((0.0, 0.0, 0.0, 0.0))


def test_objects_and_flags_are_sorted_whatever_the_input_order():
    a = ConcreteState.make(RobotConfig(()), {"b": Pose(), "a": Pose()}, flags={"y": 1, "x": 2})
    b = ConcreteState.make(RobotConfig(()), {"a": Pose(), "b": Pose()}, flags={"x": 2, "y": 1})
    assert a == b and a.digest() == b.digest()
    assert [n for n, _ in a.objects] == ["a", "b"]


def test_flag_types_are_kept_apart():
    robot = RobotConfig(())
    digests = {ConcreteState.make(robot, flags={"f": v}).digest() for v in (True, 1, 1.0, "1")}
    assert len(digests) == 4


def test_held_object_must_not_have_a_free_pose():
    with pytest.raises(ValueError):
        ConcreteState.make(RobotConfig(()), {"red": Pose()}, held=HeldObject("red", Pose()))


# The states whose digests are compared across processes: built by the same source text here
# and in each child, with names and flags given out of order and every kind of flag value, so a
# digest that depended on set or dict order, or on ``hash()`` of a string, would show.
_STATES_SOURCE = """
from common.concrete_state import ConcreteState, HeldObject, Pose, RobotConfig

states = [
    ConcreteState.make(RobotConfig((0.0, 1.0)), {"red": Pose((1.0, 2.0, 3.0))}),
    ConcreteState.make(
        RobotConfig((0.1, -0.2, 0.3), Pose((0.5, -1.5, 0.0), (0.0, 0.0, 0.3826834, 0.9238795))),
        objects={"zeta": Pose((0.6, -0.1, 0.02)), "alpha": Pose((0.5, 0.1, 0.02)),
                 "mu": Pose((0.0, 0.3, 0.1), (0.1, -0.2, 0.3, 0.9))},
        held=HeldObject("green", Pose((0.0, 0.0, 0.05))),
        flags={"mode": "idle", "crushed:alpha": True, "charge": 3, "level": 0.5,
               "hidden:mu": False},
    ),
]
"""


def _digests_in_a_child(hash_seed: str) -> dict:
    """The digests of ``_STATES_SOURCE`` computed by a fresh interpreter run with
    ``PYTHONHASHSEED=hash_seed``, and that interpreter's ``hash()`` of a string (a control)."""
    code = _STATES_SOURCE + (
        "import json\n"
        "print(json.dumps({'digests': [s.digest() for s in states], 'str_hash': hash('red')}))\n"
    )
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    run = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True,
                         text=True, timeout=60, check=True)
    return json.loads(run.stdout)


def test_digest_is_the_same_in_processes_with_different_string_hashing():
    """The coordinator merges nodes by digests computed in other processes (workers): two
    interpreters with different ``PYTHONHASHSEED`` and this one must agree on every digest."""
    here: dict = {}
    exec(_STATES_SOURCE, here)  # noqa: S102
    expected = [s.digest() for s in here["states"]]
    first, second = _digests_in_a_child("1"), _digests_in_a_child("2")
    # The control: the two children really hash strings differently.
    assert first["str_hash"] != second["str_hash"]
    assert first["digests"] == second["digests"] == expected
    assert len(set(expected)) == len(expected) and all(len(d) == 32 for d in expected)


def test_msgpack_round_trip_is_exact():
    state = _state(joints=(math.pi, -1e-300, 1.0 / 3.0))
    state = ConcreteState.make(
        RobotConfig(state.robot.joints, Pose((0.1, 0.2, 0.3), (0.0, 0.0, 0.6, 0.8))),
        dict(state.objects),
        state.held,
        dict(state.flags),
    )
    back = ConcreteState.from_msgpack(state.to_msgpack())
    assert back == state
    assert back.robot.joints == state.robot.joints  # bit-exact floats
    assert type(back.flag("crushed")) is bool and type(back.flag("charge")) is int


def test_msgpack_rejects_unknown_version():
    import msgpack

    payload = msgpack.packb({**_state().to_plain(), "v": 99})
    with pytest.raises(ValueError):
        ConcreteState.from_msgpack(payload)


finite = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)


@given(
    joints=st.lists(finite, max_size=9),
    pos=st.tuples(finite, finite, finite),
    quat=st.tuples(finite, finite, finite, finite).filter(lambda q: sum(v * v for v in q) > 1e-3),
)
def test_round_trip_and_canonical_idempotence(joints, pos, quat):
    state = ConcreteState.make(RobotConfig(joints), {"o": Pose(pos, quat)})
    assert ConcreteState.from_msgpack(state.to_msgpack()) == state
    canon = state.canonical()
    assert canon.canonical() == canon
    assert canon.digest() == state.digest()
