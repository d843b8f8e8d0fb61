"""The scale benchmark's synthetic workers answer as the toy refiner does.

``bench/synthetic_workers.py`` builds its answers on plain dicts, for speed; they must decode to
exactly what ``tests.coordinator.toy.fake_refine`` returns for the same job, or the benchmark
would measure a coordinator merging something else. Jobs come from a real solve state of the
benchmark's chain problem, first the serial path from the root, then later ones.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import msgpack

from common.refinement import RefinementResult
from coordinator.events import JobDone
from coordinator.solve_state import SolveState
from coordinator.solve_types import SolveOptions
from tests.coordinator.toy import fake_refine

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import scale  # noqa: E402
import synthetic_workers  # noqa: E402


def test_synthetic_answers_equal_the_toy_refiners():
    state = SolveState(scale.chain_instance(5), SolveOptions(time_limit=30.0))
    state.start()
    deadline = time.monotonic() + 30.0
    while state.dag is None and time.monotonic() < deadline:
        state.step(())
        time.sleep(0.01)
    assert state.dag is not None, "no root plan within 30 s"
    checked = 0
    while state.refining and checked < 12:
        jobs = state.jobs(4)
        assert jobs, "a refining solve of the chain always has a job"
        events = []
        for job in jobs:
            wire = msgpack.unpackb(job.to_msgpack(reply_to="c1", scene=False), raw=False)
            fast = RefinementResult.from_plain(synthetic_workers.toy_answer(wire, 0.1))
            slow = replace(fake_refine(job, lambda action, n: None, {}), time_s=0.1,
                           scenes=(job.scene_digest,))
            assert fast == slow
            events.append(JobDone("w", fast))
            checked += 1
        state.step(events)
    assert checked >= 12 and max(len(j.steps) for j in jobs) >= 1


def test_a_small_synthetic_run_measures_the_coordinators_turnaround():
    """A real (small) run: 4 synthetic workers over zenoh, a chain of 6 flips (32 jobs). Every
    job after a worker's first follows one of its answers, so the turnaround has one wait per
    job but the first of each worker, each well under the job's own 20 ms delay plus slack."""
    row = scale.run_once(workers=4, delay=0.02, n=6, hosts=1, time_limit=60.0)
    assert row["status"] == "solved" and row["coverage"] == 1.0
    assert row["jobs"] - 4 <= row["turnarounds"] <= row["jobs"]
    assert 0.0 < row["turnaround_median_s"] <= row["turnaround_p90_s"] < 1.0
    import coordinator.worker_pool as pool  # the run put the pool's own pieces back

    assert pool.WorkerPool._send.__name__ == "_send" and pool.queue.__name__ == "queue"
