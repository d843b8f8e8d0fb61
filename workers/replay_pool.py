"""Replay a policy file's edges in several processes: the parallel half of ``stamp validate``.

Each process builds its own PyBullet world from the file's scene and replays the edges it is
handed (:class:`workers.edge_replay.EdgeReplay`); an edge's check depends on nothing else, so the
messages are the same as in one process. The processes take the largest edges first, so that
none is left alone with a long one at the end.

A process is forked when the caller runs one thread (``stamp validate``): it starts at once with
the policy in memory. Otherwise it is spawned, since a fork copies locks that other threads hold;
the caller's main module must then be importable (the ``if __name__ == "__main__"`` idiom of
:mod:`multiprocessing`), and this module imports PyBullet only inside its functions, after
silencing its banner, because a spawned process imports the module to find them.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from collections.abc import Iterable, Sequence

from common.policy_file import PolicyFile
from workers.edge_replay import EdgeReplay, replay_steps, substeps
from workers.quiet_import import import_pybullet

PARALLEL_MIN_STATES = 5_000
"""Fewest replayed states (over all edges) worth starting processes for: a process needs about
half a second to start and build its world, the time of some 3,000 states."""


def estimated_states(policy: PolicyFile, node_ids: Iterable[int]) -> dict[int, int]:
    """How many states replaying each node's edge checks (counted without PyBullet)."""
    steps = replay_steps(policy.scene.robot)
    index = policy.index
    wrapped = policy.wrapped

    def segments(edge):
        yield from edge.segments
        for o in edge.outcomes:
            yield from o.segments

    return {node_id: sum(substeps(a, b, steps, wrapped)
                         for segment in segments(index[node_id].edge)
                         for a, b in zip(segment.path, segment.path[1:]))
            for node_id in node_ids}


def check_edges(policy: PolicyFile, node_ids: Sequence[int], *, deadline: float,
                jobs: int = 1) -> dict[int, list[str]]:
    """Each node's edge's errors (:class:`EdgeReplay`), by node id; ``deadline`` is on the
    :func:`time.monotonic` clock. With ``jobs`` > 1 and at least :data:`PARALLEL_MIN_STATES`
    states to replay, the edges are spread over that many processes."""
    import_pybullet()
    from workers.replay import load_replay_world

    sizes = estimated_states(policy, node_ids)
    jobs = min(jobs, len(node_ids))
    if jobs <= 1 or sum(sizes.values()) < PARALLEL_MIN_STATES:
        world = load_replay_world(policy.scene)
        try:
            replay = EdgeReplay(world, deadline, policy.wrapped)
            return {n: _check(replay, policy, n) for n in node_ids}
        finally:
            world.close()
    largest_first = sorted(node_ids, key=lambda n: -sizes[n])
    method = "fork" if threading.active_count() == 1 else "spawn"
    context = multiprocessing.get_context(method)
    with context.Pool(jobs, initializer=_start_process, initargs=(policy, deadline)) as pool:
        errors = dict(pool.imap_unordered(_check_in_process, largest_first))
    if None in errors.values():  # the scene did not load: say why, as one process would
        load_replay_world(policy.scene).close()
        raise RuntimeError("the replay world could not be built in a process of the pool")
    return errors


def _check(replay: EdgeReplay, policy: PolicyFile, node_id: int) -> list[str]:
    node = policy.index[node_id]
    children = {o.child: policy.index[o.child] for o in node.edge.outcomes}
    return replay.run(node.state, node.edge, children)


_process: tuple[EdgeReplay, PolicyFile] | None = None
"""In a process of :func:`check_edges`' pool: its replay and the policy."""


def _start_process(policy: PolicyFile, deadline: float) -> None:
    global _process
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    import_pybullet()
    from workers.replay import load_replay_world

    try:
        _process = (EdgeReplay(load_replay_world(policy.scene), deadline, policy.wrapped),
                    policy)
    except Exception:  # noqa: BLE001 - the parent reports a bad scene; a pool must not die here
        _process = None


def _check_in_process(node_id: int) -> tuple[int, list[str] | None]:
    if _process is None:
        return node_id, None
    replay, policy = _process
    return node_id, _check(replay, policy, node_id)
