"""The edge-resolution contract of :mod:`workers.motion`: which states a straight motion checks,
in which order, and whether an edge, a candidate path or a returned path is valid.

A straight motion ``a -> b`` is valid when ``b`` and the ``n - 1`` evenly spaced states strictly
between ``a`` and ``b`` are valid, ``n = ceil(max_i |b_i - a_i| / resolution_i)`` (a max-norm
step). The planner checks them in bisection order (the end, then midpoints of ever finer
halvings), which finds a colliding edge after a few checks; :func:`path_is_valid` re-checks a
returned path in path order. Both check the same states. Nothing here imports PyBullet or OMPL.

A caller may pass a ``certify`` function as well (a checker's certificate,
:meth:`workers.free_space.FreeSpaceCertificate.motion`): given a motion and some of its steps, it
marks the states it can prove valid, for less than checking them one by one. A long motion then
checks its first :data:`PROBE` states in bisection order (a colliding motion usually fails
there), asks ``certify`` about the rest, and checks only those it leaves, still in bisection
order: the same answer, fewer checks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from common.straight_motion import deltas, lerp

Config = tuple[float, ...]
ValidityFn = Callable[[Sequence[float]], bool]
CertifyFn = Callable[[Sequence[float], Sequence[float], int, Sequence[int]], np.ndarray]
"""``certify(a, b, n, steps) -> mask``: which of the states ``a + (k / n) (b - a)`` of the
straight motion ``a -> b``, ``k`` in ``steps``, are surely valid."""

PROBE = 3
"""States of a long motion checked one by one before the rest go to ``certify``."""
CERTIFY_MIN = 24
"""States a motion must have left after the probe for ``certify`` to be asked: below that, one
call costs about what the checks it spares do."""


def segment_count(a: Sequence[float], b: Sequence[float], resolution: Sequence[float],
                  wrapped: Sequence[int] = ()) -> int:
    """Number of steps ``n`` of the motion ``a -> b`` (see the module docstring)."""
    return max(1, math.ceil(max(abs(d) / r for d, r in zip(deltas(a, b, wrapped), resolution))
                            - 1e-12))


def _bisection_order(n: int) -> list[int]:
    """Indices 1..n, the end ``n`` first, then midpoints of ever finer halvings."""
    order = [n]
    seen = {0, n}
    queue = [(0, n)]
    while queue:
        next_queue = []
        for lo, hi in queue:
            if hi - lo < 2:
                continue
            mid = (lo + hi) // 2
            if mid not in seen:
                seen.add(mid)
                order.append(mid)
            next_queue += [(lo, mid), (mid, hi)]
        queue = next_queue
    return order


_ORDER_CACHE: dict[int, list[int]] = {}
"""Memo of :func:`_bisection_order` by step count (a pure function: no behaviour depends on it)."""


def bisection_order(n: int) -> list[int]:
    """:func:`_bisection_order` ``(n)``, memoised (do not mutate the list)."""
    order = _ORDER_CACHE.get(n)
    if order is None:
        order = _bisection_order(n)
        if n <= 4096:
            _ORDER_CACHE[n] = order
    return order


def motion_is_valid(
    a: Sequence[float], b: Sequence[float], is_valid: ValidityFn, resolution: Sequence[float],
    wrapped: Sequence[int] = (), *, end_valid: bool = False, certify: CertifyFn | None = None,
) -> bool:
    """Whether the straight motion ``a -> b`` is valid (``a`` itself is assumed valid, and ``b``
    too with ``end_valid``: a caller that has just checked it need not pay for it twice); see
    the module docstring for ``certify``."""
    n = segment_count(a, b, resolution, wrapped)
    order = bisection_order(n)
    start = 1 if end_valid else 0
    if wrapped:
        delta = deltas(a, b, wrapped)
        for k in range(start, len(order)):
            if not is_valid(lerp(a, delta, order[k] / n, wrapped)):
                return False
        return True
    # The arm's hot path: no wrapped coordinate, so no per-state wrapping.
    delta = [y - x for x, y in zip(a, b)]
    probe = len(order)
    if certify is not None and len(order) - start - PROBE >= CERTIFY_MIN:
        probe = start + PROBE
    for k in range(start, probe):
        t = order[k] / n
        if not is_valid([x + d * t for x, d in zip(a, delta)]):
            return False
    if probe == len(order):
        return True
    rest = order[probe:]
    for i, surely in zip(rest, certify(a, b, n, rest).tolist()):
        if not surely:
            t = i / n
            if not is_valid([x + d * t for x, d in zip(a, delta)]):
                return False
    return True


def segments_are_valid(
    path: Sequence[Sequence[float]], is_valid: ValidityFn, resolution: Sequence[float],
    wrapped: Sequence[int] = (), *, certify: CertifyFn | None = None,
) -> bool:
    """Whether every motion of ``path`` is valid, its vertices all assumed valid.

    The motions' states are checked together, round by round (each motion's next state in
    bisection order per round), so that a candidate path with one colliding motion is rejected
    before its other motions are checked whole. With ``certify`` (and no wrapped coordinate),
    the states after :data:`PROBE` rounds go to it at once, and only those it leaves are
    checked, in the same order.
    """
    motions = []
    for a, b in zip(path, path[1:]):
        n = segment_count(a, b, resolution, wrapped)
        motions.append((a, deltas(a, b, wrapped), n, bisection_order(n)))
    rounds = max((len(order) for *_, order in motions), default=0)
    probe = rounds
    if certify is not None and not wrapped:
        left = sum(max(0, len(order) - 1 - PROBE) for *_, order in motions)
        if left >= CERTIFY_MIN:
            probe = 1 + PROBE
    for k in range(1, probe):  # index 0 of each order is the motion's end: a vertex
        for a, delta, n, order in motions:
            if k < len(order) and not is_valid(lerp(a, delta, order[k] / n, wrapped)):
                return False
    if probe == rounds:
        return True
    surely = [certify(a, b, n, order[probe:]).tolist() if len(order) > probe else []
              for (a, _, n, order), b in zip(motions, path[1:])]
    for k in range(probe, rounds):
        for (a, delta, n, order), proved in zip(motions, surely):
            if (k < len(order) and not proved[k - probe]
                    and not is_valid(lerp(a, delta, order[k] / n, wrapped))):
                return False
    return True


def interpolate(path: Sequence[Sequence[float]], resolution: Sequence[float],
                wrapped: Sequence[int] = ()) -> Iterator[Config]:
    """Every state the resolution contract checks along ``path``, in order, endpoints included."""
    if not path:
        return
    yield tuple(path[0])
    for a, b in zip(path, path[1:]):
        n = segment_count(a, b, resolution, wrapped)
        delta = deltas(a, b, wrapped)
        for i in range(1, n):
            yield tuple(lerp(a, delta, i / n, wrapped))
        yield tuple(b)


def path_is_valid(
    path: Sequence[Sequence[float]], is_valid: ValidityFn, resolution: Sequence[float],
    wrapped: Sequence[int] = (),
) -> bool:
    """Whether every state of :func:`interpolate` ``(path, resolution, wrapped)`` is valid."""
    return all(is_valid(q) for q in interpolate(path, resolution, wrapped))
