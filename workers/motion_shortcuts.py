"""Cheap path searches around the OMPL planner of :mod:`workers.motion`.

- :func:`via_point_path`: before the planner, try paths ``start -> v -> goal`` through one via
  point ``v``, drawn near the midpoint of the straight motion first, then anywhere in the limits
  (but for wrapped coordinates, kept at the midpoint's). Most queries
  the straight motion fails end up, planned and simplified, as one via point anyway; finding it
  directly costs a fraction of the checks, and the midpoint draws keep such paths short.
- :func:`shortcut_path`: after the planner, keep the path's first vertex and join each kept
  vertex to the farthest later one it has a valid straight motion to (greedy, deterministic).

Both only add straight motions between vertices, each checked whole at the call's resolution,
so their paths keep the resolution contract of :mod:`workers.motion_edges`.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Collection, Sequence

from common.straight_motion import deltas, lerp
from workers.motion_edges import (
    CertifyFn,
    Config,
    ValidityFn,
    motion_is_valid,
    segments_are_valid,
)

VIA_TRIES = 50
"""Default number of via points :func:`via_point_path` draws before giving up."""
VIA_NEAR_TRIES = 10
"""How many of them are drawn around the midpoint (the others uniformly in the limits)."""
VIA_SPREAD = (0.05, 0.25)
"""Standard deviation of the midpoint draws, as a fraction of each coordinate's range: the
first draw's and the last's (growing linearly in between)."""


def _draw(rng: random.Random, k: int, mid: Sequence[float],
          limits: Sequence[tuple[float, float]], wrapped: Sequence[int]) -> list[float]:
    """The ``k``-th via point; wrapped coordinates (a base yaw) stay at the midpoint's, so a via
    path turns exactly as the straight motion does (the shorter way, no detour)."""
    first, last = VIA_SPREAD
    spread = first + (last - first) * k / max(1, VIA_NEAR_TRIES - 1)
    v = []
    for i, (m, (lo, hi)) in enumerate(zip(mid, limits)):
        if i in wrapped:
            v.append(m)
        elif k >= VIA_NEAR_TRIES:
            v.append(rng.uniform(lo, hi))
        else:
            v.append(min(hi, max(lo, m + rng.gauss(0.0, spread * (hi - lo)))))
    return v


def via_point_path(
    start: Config, goal: Config, is_valid: ValidityFn, limits: Sequence[tuple[float, float]],
    resolution: Sequence[float], *, seed: int, tries: int = VIA_TRIES,
    wrapped: Sequence[int] = (), stop: Callable[[], bool] = lambda: False,
    certify: CertifyFn | None = None,
) -> tuple[Config, Config, Config] | None:
    """A valid path ``(start, v, goal)``, or ``None`` after ``tries`` draws (or once ``stop()``).

    ``start`` and ``goal`` are assumed valid. Each draw costs one check when ``v`` is invalid,
    and the two motions are checked together (:func:`segments_are_valid`), so a draw with a
    colliding motion is rejected after a few checks. Draws are seeded by ``seed`` alone.
    ``certify`` spares checks of long motions (:mod:`workers.motion_edges`).
    """
    rng = random.Random(seed)
    mid = lerp(start, deltas(start, goal, wrapped), 0.5, wrapped)
    for k in range(tries):
        if stop():
            return None
        v = tuple(_draw(rng, k, mid, limits, wrapped))
        if is_valid(v) and segments_are_valid((start, v, goal), is_valid, resolution, wrapped,
                                              certify=certify):
            return start, v, goal
    return None


def shortcut_path(
    path: Sequence[Config], is_valid: ValidityFn, resolution: Sequence[float], *,
    wrapped: Sequence[int] = (), stop: Callable[[], bool] = lambda: False,
    known_invalid: Collection[tuple[int, int]] = (),
    certify: CertifyFn | None = None,
) -> list[Config]:
    """``path`` (every vertex valid, consecutive ones joined by valid motions) with vertices
    skipped: from each kept vertex ``i``, the farthest ``j`` whose motion ``i -> j`` is valid is
    kept next. ``known_invalid`` are index pairs not to try (e.g. the straight motion from the
    first to the last vertex, already refused). Once ``stop()`` holds, the rest of ``path`` is
    kept as it is. ``certify`` spares checks of long motions (:mod:`workers.motion_edges`).
    """
    out = [path[0]]
    i, last = 0, len(path) - 1
    while i < last:
        j = i + 1
        for candidate in range(last, i + 1, -1):
            if stop():
                break
            if (i, candidate) in known_invalid:
                continue
            if motion_is_valid(path[i], path[candidate], is_valid, resolution, wrapped,
                               end_valid=True, certify=certify):
                j = candidate
                break
        out.append(path[j])
        i = j
    return out
