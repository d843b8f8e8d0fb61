"""Every domain and problem of the public IPPC 2006/2008 files parses; grounding works on them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from common.grounding import ground
from common.ppddl import load
from tests.conftest import shared_path


def _resolve(path: Path) -> Path:
    """Some files are flattened symbolic links: their whole text is a relative path to the real file."""
    text = path.read_text().strip()
    if "(" not in text and text.endswith(".pddl"):
        return (path.parent / text).resolve()
    return path


def _problem_sets() -> list[tuple[list[Path], str]]:
    root = shared_path("ppddl")
    sets = []
    for folder in sorted(p for p in root.glob("*/*") if p.is_dir()):
        domain = folder / "domain.pddl"
        for problem in sorted(folder.glob("*.pddl")):
            if problem.name == "domain.pddl":
                continue
            real = _resolve(problem)
            files = [real]
            embedded = re.search(r"\(\s*define\s*\(\s*domain", real.read_text(), re.IGNORECASE)
            if not embedded:  # a problem carrying its own domain is passed alone, so that one is used
                files.insert(0, real.parent / "domain.pddl" if (real.parent / "domain.pddl").exists() else domain)
            sets.append((files, f"{folder.parent.name}/{folder.name}/{problem.name}"))
    return sets


def test_every_benchmark_file_parses():
    sets = _problem_sets()
    assert len(sets) >= 280
    for files, name in sets:
        parsed = load(files)
        assert parsed.domain.actions, name
        assert parsed.problem.goal is not None, name


@pytest.mark.parametrize("folder", ["ippc2008/triangle-tireworld", "ippc2006/blocksworld", "ippc2006/drive",
                                    "ippc2008/sysAdmin-SLP", "ippc2008/ex-blocksworld", "ippc2006/random"])
def test_benchmark_problems_ground_with_their_initial_state_applicable(folder):
    for files, name in _problem_sets():
        if not name.startswith(folder) or not ("p01" in name or "p02" in name):
            continue
        task = ground(load(files))
        assert task.atoms, name
        assert task.applicable(task.init) or task.is_goal(task.init), name


def test_sysadmin_largest_problem_grounds_without_expanding_effects():
    """1,920 computers: each action's effect quantifies over all of them (2^1919 outcomes), so
    grounding must leave effects uncompiled until a solver asks for them."""
    folder = shared_path("ppddl", "ippc2008", "sysAdmin-SLP")
    task = ground(load([folder / "domain.pddl", folder / "p15-n1920-l960-s15.pddl"]))
    assert len(task.actions) == 1920
    assert task.applicable(task.init) == list(range(1920))
