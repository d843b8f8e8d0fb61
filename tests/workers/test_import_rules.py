"""The layering rules of DESIGN.md section 3, for the modules of this layer."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from tests.test_import_rules import WORKER_BANNED, copy_of_the_tree, import_path


def _modules_after_import(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120)
    return set(out.stdout.split())


def test_common_modules_never_import_pybullet_or_ompl():
    for module in ("common.concrete_state", "common.scene"):
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl")}, module


def test_pure_worker_modules_need_neither_simulator_nor_planner():
    for module in ("workers.scenes", "workers.concretize"):
        loaded = _modules_after_import(module)
        assert not {m for m in loaded if m.split(".")[0] in ("pybullet", "ompl")}, module


WORKER_MODULES = ("workers.world", "workers.collision", "workers.motion", "workers.ik",
                  "workers.service")


@pytest.mark.parametrize("module", WORKER_MODULES)
def test_no_import_chain_from_a_worker_module_reaches_the_web_stack(module):
    """Read statically (``ast``), every import followed through the project, function-level
    ones too: whether FastAPI is installed, or which functions a test calls, does not matter."""
    chain = import_path(module, WORKER_BANNED)
    assert chain is None, " -> ".join(chain)


def test_the_static_check_fails_for_a_worker_module_importing_fastapi_through_a_helper(tmp_path):
    """In a copy of the tree: ``workers.ik`` imports a new helper whose function imports FastAPI;
    the check names the chain (and the real tree still passes)."""
    tree = copy_of_the_tree(tmp_path)
    (tree / "workers" / "_web_helper.py").write_text("def app():\n    import fastapi\n")
    ik = tree / "workers" / "ik.py"
    ik.write_text(ik.read_text() + "\nfrom workers import _web_helper\n")
    assert import_path("workers.ik", WORKER_BANNED, tree) == [
        "workers.ik", "workers._web_helper", "fastapi"]
    assert import_path("workers.ik", WORKER_BANNED) is None


def test_a_worker_process_does_not_load_the_web_stack_it_could_load():
    """At run time too (a dynamic import escapes ``ast``). FastAPI and uvicorn are installed
    here, so their absence from ``sys.modules`` means they were not imported."""
    assert importlib.util.find_spec("fastapi") and importlib.util.find_spec("uvicorn")
    loaded = _modules_after_import(", ".join(WORKER_MODULES))
    assert "workers.service" in loaded
    assert not {m for m in loaded if m.split(".")[0] in ("fastapi", "uvicorn", "starlette")}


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
