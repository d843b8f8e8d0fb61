"""The layering rules of DESIGN.md section 3, for the modules of this layer."""

from __future__ import annotations

import subprocess
import sys


def _modules_after_import(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_common_modules_never_import_pybullet_or_ompl():
    for module in ("common.concrete_state", "common.scene"):
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl")}, module


def test_pure_worker_modules_need_neither_simulator_nor_planner():
    for module in ("workers.scenes", "workers.concretize"):
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl")}, module


def test_workers_never_import_the_web_stack():
    for module in ("workers.world", "workers.collision", "workers.motion", "workers.ik"):
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("fastapi", "uvicorn")}, module


def test_coordinator_and_abstract_domain_sides_never_import_pybullet_or_ompl():
    modules = ("cli.main", "coordinator.scheduler", "coordinator.worker_pool",
               "coordinator.local_workers", "cli.solve_command", "common.transport",
               "domains.registry", "domains.cluttered_table", "domains.find_the_can")
    for module in modules:
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl")}, module


def test_building_the_cli_and_domain_instances_stays_off_the_simulator():
    code = ("import sys, cli.main; cli.main.build_parser(); "
            "from domains.registry import get_domain; "
            "[get_domain(d).build(seed=1) for d in ('cluttered_table', 'find_the_can')]; "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pybullet', 'ompl', 'numpy'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [], out.stdout


def test_workers_service_never_imports_the_web_stack():
    loaded = _modules_after_import("workers.service")
    assert not {m for m in loaded if m.split(".")[0] in ("fastapi", "uvicorn")}
