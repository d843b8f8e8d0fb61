"""The start-up and throughput benchmarks measure what they say: a real ``stamp solve`` process
whose moments come in order, a cold run without the tree's bytecode, and a batch whose every
job is refined by the worker's own job handler."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import startup  # noqa: E402
import throughput  # noqa: E402


def test_a_solve_is_timed_from_its_process_start_to_its_exit():
    run = startup.run_once(ROOT, "warm", "find_the_can", 1)
    assert run.status == "solved"
    # The solve's own clock starts after the process does; the result comes before the exit.
    assert 0.0 < run.time_s < run.to_solved <= run.to_exit


def test_cold_means_no_bytecode_of_the_tree_and_nothing_else(tmp_path):
    for package in ("cli", "workers", "docs"):
        (tmp_path / package / "sub" / "__pycache__").mkdir(parents=True)
        (tmp_path / package / "sub" / "__pycache__" / "m.cpython-311.pyc").write_bytes(b"x")
    startup.drop_bytecode(tmp_path)
    assert not (tmp_path / "cli" / "sub" / "__pycache__").exists()
    assert not (tmp_path / "workers" / "sub" / "__pycache__").exists()
    assert (tmp_path / "docs" / "sub" / "__pycache__" / "m.cpython-311.pyc").exists()


def test_the_inline_batch_refines_every_job_of_the_scaling_section():
    row = throughput.inline(ROOT, "clear-delicate-4", 2)
    # clear-delicate-4: four delicate cans off the table, each a pick and a place, from the root.
    assert row["jobs"] == 2 and row["refined_actions"] == 2 * 8
    assert row["actions_per_s"] > 0
