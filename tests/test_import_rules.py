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
- only ``coordinator/api`` and ``coordinator/service`` (and ``cli``) use the web stack, and no
  chain of imports (function-level ones too) from what a worker process runs (``stamp worker``'s
  module, ``workers.service``, the executor and its job, every domain's refiners) reaches it,
  nor any ``coordinator`` module; a copy of the tree with such a chain added shows the check
  finds it.
"""

from __future__ import annotations

import ast
import functools
import shutil
import subprocess
import sys
import tomllib
from collections import deque
from collections.abc import Iterable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cli", "common", "coordinator", "domains", "workers")
SIMULATION = {"pybullet", "pybullet_data", "ompl"}
WEB = {"fastapi", "starlette", "uvicorn", "pydantic", "httptools", "uvloop"}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the project's packages under ``root``, by dotted name."""
    return {module_name(p, root): p for package in PACKAGES for p in (root / package).rglob("*.py")}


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


def imports(path: Path, module_level_only: bool = False, root: Path = ROOT) -> Iterator[str]:
    """The modules ``path`` imports: anywhere in it, or only those it runs when imported
    (outside functions and ``if TYPE_CHECKING:`` blocks)."""
    stat = path.stat()
    yield from _imports(path, stat.st_mtime_ns, stat.st_size, module_level_only, root)


@functools.lru_cache(maxsize=None)
def _imports(path: Path, _mtime: int, _size: int, module_level_only: bool,
             root: Path) -> tuple[str, ...]:
    """:func:`imports`, parsed once per version of the file (the walks below visit each module
    from many places)."""
    return tuple(_parse_imports(path, module_level_only, root))


def _parse_imports(path: Path, module_level_only: bool, root: Path) -> Iterator[str]:
    tree = ast.parse(path.read_text(), str(path))
    name = module_name(path, root)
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


def offenders(prefix: str, banned: set[str], exempt: tuple[str, ...] = (),
              root: Path = ROOT) -> list[str]:
    found = []
    for name, path in modules(root).items():
        if not (name == prefix or name.startswith(prefix + ".")) or name.startswith(exempt):
            continue
        for imported in imports(path, root=root):
            if top(imported) in banned:
                found.append(f"{path.relative_to(root)} imports {imported}")
    return sorted(set(found))


def _import_graph_walk(start: str, root: Path, module_level_only: bool) -> dict[str, str | None]:
    """Breadth first from the project module ``start`` along its imports: every module reached
    (project modules by name, third-party ones by their top-level name), each mapped to the
    module that first imported it (``start`` to ``None``)."""
    known = modules(root)
    parent: dict[str, str | None] = {start: None}
    todo = deque([start])
    while todo:
        name = todo.popleft()
        path = known.get(name)
        if path is None:
            continue  # third party: not followed
        for imported in imports(path, module_level_only, root):
            if top(imported) in PACKAGES:
                # "from a.b import c": a.b, and a.b.c when c is a module; parents load too.
                parts = imported.split(".")
                reached = [c for c in (".".join(parts[:i]) for i in range(1, len(parts) + 1))
                           if c in known]
            else:
                reached = [top(imported)]
            for module in reached:
                if module not in parent:
                    parent[module] = name
                    todo.append(module)
    return parent


def module_level_closure(start: str, root: Path = ROOT) -> set[str]:
    """Every module the project module ``start`` loads at import time, followed through the
    project's own modules (third-party ones by their top-level name)."""
    return set(_import_graph_walk(start, root, module_level_only=True))


def _banned(module: str, banned: Iterable[str]) -> bool:
    return any(module == b or module.startswith(b + ".") for b in banned)


def import_path(start: str, banned: Iterable[str], root: Path = ROOT,
                module_level_only: bool = False) -> list[str] | None:
    """The shortest chain of imports from ``start`` to a module in ``banned`` (a package name
    covers its submodules), function-level imports included unless ``module_level_only``:
    ``["workers.x", "common.y", "fastapi"]``; ``None`` when there is none."""
    banned = tuple(banned)
    parent = _import_graph_walk(start, root, module_level_only)
    for module in parent:  # in breadth-first order: the first hit has the shortest chain
        if _banned(module, banned):
            chain = [module]
            while (before := parent[chain[-1]]) is not None:
                chain.append(before)
            return chain[::-1]
    return None


def worker_entry_points(root: Path = ROOT) -> list[str]:
    """What a worker process runs: its service loop (``stamp worker``), the executor child and
    the job it runs, and every domain's refiners (the ``stamp.refiners`` entry points)."""
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    refiners = project["entry-points"]["stamp.refiners"].values()
    return ["cli.network_commands", "workers.service", "workers.executor", "workers.refine_path",
            *sorted({target.split(":")[0] for target in refiners})]


WORKER_BANNED = (*sorted(WEB), "coordinator", "cli.serve_command", "cli.client_commands")
"""What no import path from a worker entry point may reach: the web stack, any coordinator
module (``coordinator.api`` among them) and the command-line modules that serve or call it."""


def copy_of_the_tree(tmp_path: Path) -> Path:
    """The project's packages and ``pyproject.toml`` copied under ``tmp_path`` (to break a rule
    in, never in the real tree)."""
    tree = tmp_path / "tree"
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tree / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return tree


def test_the_checker_sees_imports_inside_functions_and_relative_ones(tmp_path):
    tree = copy_of_the_tree(tmp_path)
    sample = tree / "common" / "_import_rules_probe.py"
    sample.write_text("from . import scene\n\ndef f():\n    import pybullet\n")
    assert "common.scene" in set(imports(sample, root=tree))
    assert offenders("common", SIMULATION, root=tree) == [
        "common/_import_rules_probe.py imports pybullet"]
    assert offenders("common", SIMULATION) == []  # the real tree is untouched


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


def test_no_import_path_from_a_worker_entry_point_reaches_the_web_stack():
    """Every import (function-level ones too: a call may run them) followed transitively from
    what a worker runs: none reaches FastAPI, uvicorn, ``coordinator.api`` or the rest."""
    entries = worker_entry_points()
    assert "domains.find_the_can.refiners" in entries  # the refiners are read from pyproject
    reached = set()
    for entry in entries:
        assert import_path(entry, WORKER_BANNED) is None, import_path(entry, WORKER_BANNED)
        reached |= set(_import_graph_walk(entry, ROOT, module_level_only=False))
    # The walk is followed through the project: the simulator and planner modules are reached.
    assert {"workers.executor", "workers.motion", "pybullet", "ompl"} <= reached


def test_the_worker_check_finds_a_web_import_two_modules_away(tmp_path):
    """In a copy of the tree, a worker module that imports a helper whose function imports
    uvicorn, and a refiner that imports the HTTP app: the check names both chains."""
    tree = copy_of_the_tree(tmp_path)
    (tree / "common" / "_web_probe.py").write_text("def serve():\n    import uvicorn\n")
    refine_path = tree / "workers" / "refine_path.py"
    refine_path.write_text(refine_path.read_text() + "\nfrom common import _web_probe\n")
    refiners = tree / "domains" / "find_the_can" / "refiners.py"
    refiners.write_text(refiners.read_text()
                        + "\n\ndef _status():\n    from coordinator.api import app\n")
    assert import_path("workers.refine_path", WORKER_BANNED, tree) == [
        "workers.refine_path", "common._web_probe", "uvicorn"]
    assert import_path("workers.service", WORKER_BANNED, tree)[-2:] == [
        "common._web_probe", "uvicorn"]
    chain = import_path("domains.find_the_can.refiners", WORKER_BANNED, tree)
    assert chain[0] == "domains.find_the_can.refiners" and chain[1] == "coordinator"
    assert import_path("domains.find_the_can.refiners", ("coordinator.api",), tree) == [
        "domains.find_the_can.refiners", "coordinator.api"]
    # Module-level only, a function-level import is not seen: hence the full walk above.
    assert import_path("domains.find_the_can.refiners", ("coordinator.api",), tree,
                       module_level_only=True) is None


def test_the_stamp_command_loads_no_web_stack_before_its_sub_command_runs():
    """``stamp worker`` starts as ``cli.main``: what that loads at import time (every
    sub-command's module) reaches no web stack and no coordinator service."""
    loaded = module_level_closure("cli.main")
    assert "cli.network_commands" in loaded and "cli.serve_command" in loaded
    assert not loaded & WEB, sorted(loaded & WEB)
    assert not {m for m in loaded if _banned(m, ("coordinator.api", "coordinator.service"))}


def test_the_stamp_command_loads_no_http_client_before_its_sub_command_runs():
    """Every worker process starts as ``cli.main``: the client commands' HTTP stack (urllib's
    request module, http.client, ssl: about 40 ms of start-up) comes with the first request,
    not with the module. Run in a fresh interpreter: the standard library's own imports count."""
    probe = ("import sys, cli.main; print(' '.join(sorted(m for m in "
             "('urllib.request', 'urllib.error', 'http.client', 'ssl') if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True).stdout.split()
    assert out == []


def test_the_http_api_loads_no_simulator_and_no_worker_module():
    loaded = module_level_closure("coordinator.api.app")
    assert "fastapi" in loaded and "coordinator.scheduler" in loaded
    assert not loaded & SIMULATION, sorted(loaded & SIMULATION)
    assert not {m for m in loaded if top(m) == "workers"}
