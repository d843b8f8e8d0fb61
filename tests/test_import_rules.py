"""The layering rules of DESIGN.md section 3, read statically from every module's imports.

Every ``import`` and ``from ... import`` of the project's packages is found with ``ast``
(function-level ones too), so a rule breaks the moment a file breaks it, whether or not a test
happens to import that file:

- ``common/`` imports nothing of ``coordinator``, ``workers``, ``domains`` or ``cli``;
- ``coordinator/`` and ``common/`` never import PyBullet or OMPL, and ``coordinator/`` never
  imports ``cli``;
- ``workers/`` never imports the web stack (FastAPI, Starlette, uvicorn, pydantic), nor
  ``coordinator`` or ``cli``;
- a domain's abstract side (everything but ``refiners.py``) imports neither the simulator, the
  planner nor ``workers``;
- only ``coordinator/api`` and ``coordinator/service`` (and ``cli``) use the web stack, and what a
  worker process loads at module level (``workers.service`` and everything it imports, followed
  through the project's modules) reaches none of it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cli", "common", "coordinator", "domains", "workers")
SIMULATION = {"pybullet", "pybullet_data", "ompl"}
WEB = {"fastapi", "starlette", "uvicorn", "pydantic", "httptools", "uvloop"}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def _names(node: ast.Import | ast.ImportFrom, package: str) -> Iterator[str]:
    """What one import statement names, as absolute module paths (``from a import b`` gives
    ``a`` and ``a.b``: ``b`` may be a module)."""
    if isinstance(node, ast.Import):
        yield from (alias.name for alias in node.names)
        return
    name = node.module or ""
    if node.level:
        base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
        name = f"{base}.{node.module}" if node.module else base
    yield name
    yield from (f"{name}.{alias.name}" for alias in node.names)


def imports(path: Path, module_level_only: bool = False) -> Iterator[str]:
    """The modules ``path`` imports: anywhere in it, or only those it runs when imported
    (outside functions and ``if TYPE_CHECKING:`` blocks)."""
    tree = ast.parse(path.read_text(), str(path))
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    if not module_level_only:
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                yield from _names(node, package)
        return
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield from _names(node, package)
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
        elif isinstance(node, ast.If | ast.Try | ast.With):
            todo.extend(child for field in ("body", "orelse", "finalbody", "handlers")
                        for child in getattr(node, field, ()))
        elif isinstance(node, ast.ExceptHandler):
            todo.extend(node.body)


def top(name: str) -> str:
    return name.split(".")[0]


def offenders(prefix: str, banned: set[str], exempt: tuple[str, ...] = ()) -> list[str]:
    found = []
    for name, path in modules().items():
        if not (name == prefix or name.startswith(prefix + ".")) or name.startswith(exempt):
            continue
        for imported in imports(path):
            if top(imported) in banned:
                found.append(f"{path.relative_to(ROOT)} imports {imported}")
    return sorted(set(found))


def module_level_closure(start: str) -> set[str]:
    """Every module the project module ``start`` loads at import time, followed through the
    project's own modules (third-party ones by their top-level name)."""
    known = modules()
    seen, todo, outside = set(), [start], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = known.get(name)
        if path is None:
            continue
        for imported in imports(path, module_level_only=True):
            if top(imported) in PACKAGES:
                # "from a.b import c": a.b, and a.b.c when c is a module; parents load too.
                parts = imported.split(".")
                for i in range(1, len(parts) + 1):
                    candidate = ".".join(parts[:i])
                    if candidate in known:
                        todo.append(candidate)
            else:
                outside.add(top(imported))
    return seen | outside


def test_the_checker_sees_imports_inside_functions_and_relative_ones(tmp_path):
    sample = ROOT / "common" / "_import_rules_probe.py"
    sample.write_text("from . import scene\n\ndef f():\n    import pybullet\n")
    try:
        assert "common.scene" in set(imports(sample))
        assert offenders("common", SIMULATION) == ["common/_import_rules_probe.py imports "
                                                   "pybullet"]
    finally:
        sample.unlink()


def test_common_imports_no_other_layer():
    assert offenders("common", {"coordinator", "workers", "domains", "cli"}) == []


def test_coordinator_and_common_never_import_the_simulator_or_the_planner():
    assert offenders("common", SIMULATION) == []
    assert offenders("coordinator", SIMULATION) == []


def test_only_the_cli_wires_the_cli():
    for package in ("common", "coordinator", "domains", "workers"):
        assert offenders(package, {"cli"}) == [], package


def test_workers_never_import_the_web_stack_nor_the_coordinator():
    assert offenders("workers", WEB | {"coordinator", "cli"}) == []


def test_the_web_stack_stays_in_the_api_and_the_service():
    assert offenders("coordinator", WEB, exempt=("coordinator.api", "coordinator.service")) == []
    assert offenders("common", WEB) == [] and offenders("domains", WEB) == []


@pytest.mark.parametrize("domain", ["cluttered_table", "find_the_can"])
def test_a_domain_s_abstract_side_needs_neither_simulator_nor_workers(domain):
    exempt = (f"domains.{domain}.refiners",)
    assert offenders(f"domains.{domain}", SIMULATION | {"workers", "coordinator"},
                     exempt=exempt) == []


def test_what_a_worker_process_loads_reaches_no_web_stack():
    loaded = module_level_closure("workers.service")
    assert "workers.executor" in loaded  # the closure is followed
    loaded |= module_level_closure("workers.refine_path")  # what the executor child runs
    assert not loaded & WEB, sorted(loaded & WEB)
    assert not {m for m in loaded if top(m) in ("coordinator", "cli")}


def test_the_http_api_loads_no_simulator_and_no_worker_module():
    loaded = module_level_closure("coordinator.api.app")
    assert "fastapi" in loaded and "coordinator.scheduler" in loaded
    assert not loaded & SIMULATION, sorted(loaded & SIMULATION)
    assert not {m for m in loaded if top(m) == "workers"}
