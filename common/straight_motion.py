"""What a straight motion between two configuration vectors is: the one definition that motion
planners, the validator's replay and the renderer share (the policy file's meaning of "consecutive
waypoints are joined by a straight motion").

Every coordinate moves linearly from ``a`` to ``b``, except the **wrapped** ones (a mobile or
flying robot's base yaw, :attr:`common.scene.RobotSpec.wrapped`): an angle in ``[-pi, pi]``
that turns the shorter way round, through ``±pi`` when that is shorter (from 3.1 to -3.1 rad is
a turn of 0.083 rad, not of 6.2). An intermediate wrapped value is brought back into
``[-pi, pi]``. A turn of exactly ``pi`` goes the positive way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """``angle`` brought into ``[-pi, pi]`` (``pi`` stays ``pi``, ``-pi`` stays ``-pi``)."""
    if -math.pi <= angle <= math.pi:
        return angle
    wrapped = math.fmod(angle + math.pi, TWO_PI)
    if wrapped < 0.0:
        wrapped += TWO_PI
    return wrapped - math.pi


def angle_delta(a: float, b: float) -> float:
    """The signed shorter turn from ``a`` to ``b`` (rad, in ``(-pi, pi]``)."""
    d = math.fmod(b - a, TWO_PI)
    if d > math.pi:
        d -= TWO_PI
    elif d <= -math.pi:
        d += TWO_PI
    return d


def deltas(a: Sequence[float], b: Sequence[float], wrapped: Sequence[int] = ()) -> list[float]:
    """How far each coordinate moves from ``a`` to ``b`` (signed; wrapped ones the shorter way)."""
    out = [y - x for x, y in zip(a, b)]
    for i in wrapped:
        out[i] = angle_delta(a[i], b[i])
    return out


def lerp(a: Sequence[float], delta: Sequence[float], t: float, wrapped: Sequence[int] = ()
         ) -> list[float]:
    """The state at fraction ``t`` of the straight motion from ``a`` by ``delta``
    (:func:`deltas`), wrapped coordinates back in ``[-pi, pi]``."""
    q = [x + d * t for x, d in zip(a, delta)]
    for i in wrapped:
        q[i] = wrap_angle(q[i])
    return q


def distance(a: Sequence[float], b: Sequence[float], wrapped: Sequence[int] = ()) -> float:
    """Max-norm length of the straight motion ``a -> b``."""
    return max((abs(d) for d in deltas(a, b, wrapped)), default=0.0)
