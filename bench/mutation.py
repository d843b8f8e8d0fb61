"""Mutation testing of the core: how many small deliberate bugs the test suite catches.

For each listed module, every mutant of ``bench/mutation_ops.py`` (or a seeded sample of
``--sample`` per module) is written into a private copy of the repository, and the module's tests
(``TESTS`` below) run there with ``pytest -x``: first the tests that ran the mutated lines in a
clean run under coverage (per-test contexts), then, if those pass, every test of the module (a
test may run the line in another process, where coverage does not see it). A mutant is
**killed** when they fail (or the module no longer imports), **timeout** when they run past
``--timeout`` (a mutant that makes the code loop: also caught), and **survived** when they pass. The score is killed + timeout over all mutants; the
mutants in ``EQUIVALENT`` (no behaviour changes) are listed with their reason and are not
counted as killed. ``NAMED`` are the hand-written bugs the suite once missed; each must be
killed. Both tables are in ``bench/mutation_cases.py``.

Results go to ``bench/results/mutation.json`` after every mutant (``--resume`` skips those done
on an unchanged module), and the table and the survivors to stdout.

Usage: ``python bench/mutation.py [--modules coordinator/merge.py ...] [--sample 30]
[--seed 1] [--jobs 1] [--named-only] [--resume] [--retest-survivors] [--report-only]``
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import itertools
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutation_cases import EQUIVALENT, NAMED  # noqa: E402
from mutation_ops import Mutant, apply, mutants  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results" / "mutation.json"

COORDINATOR = ["tests/coordinator/test_plan_eval.py", "tests/coordinator/test_policy_dag.py",
               "tests/coordinator/test_frontier_order.py", "tests/coordinator/test_hplan.py",
               "tests/coordinator/test_scheduler.py", "tests/test_policy_tree.py"]
SSP = ["tests/test_ssp_solver.py", "tests/test_ssp_cli_cases.py", "tests/test_ssp_graph.py"]
VALIDATE = ["tests/workers/test_validate_rejects.py", "tests/workers/test_validate.py",
            "tests/workers/test_replay_world.py", "tests/test_cli_validate.py",
            "tests/workers/test_validate_render.py",
            "tests/domains/test_keva.py::test_a_plank_placed_without_support_fails_the_stability_"
            "check"]
POOL = ["tests/transport/test_worker_pool_cases.py", "tests/transport/test_worker_pool.py",
        "tests/transport/test_faults.py"]
GROUNDING = ["tests/test_effects.py", "tests/test_grounding_oracle.py",
             "tests/test_grounding_lazy.py", "tests/test_ssp_solver.py"]
FREE_SPACE = ["tests/workers/test_free_space.py", "tests/workers/test_motion_edges.py",
              "tests/workers/test_motion.py"]
TESTS = {
    "coordinator/ssp/lao.py": SSP + ["tests/coordinator/test_hplan.py"],
    "coordinator/ssp/graph.py": SSP + ["tests/test_ssp_graph.py"],
    "coordinator/ssp/traps.py": SSP,
    "coordinator/ssp/heuristics.py": SSP,
    "coordinator/plan_eval.py": COORDINATOR,
    "coordinator/policy_dag.py": COORDINATOR,
    "coordinator/merge.py": COORDINATOR,
    "coordinator/solve_state.py": COORDINATOR,
    "coordinator/scheduler.py": COORDINATOR + ["tests/service/test_api.py"],
    "coordinator/worker_pool.py": POOL,
    "coordinator/pool_workers.py": POOL,
    "workers/validate.py": VALIDATE,
    "workers/replay.py": VALIDATE + ["tests/workers/test_collision.py"],
    "common/effects.py": GROUNDING,
    "common/conditions.py": GROUNDING,
    "workers/free_space.py": FREE_SPACE,
    "workers/robot_spheres.py": FREE_SPACE,
    "workers/self_pair_tables.py": FREE_SPACE,
    "workers/sphere_cover.py": FREE_SPACE,
    "workers/batch_fk.py": FREE_SPACE,
}
"""The modules mutated, each with the tests that run against its mutants."""
NAMED_ONLY_TESTS = {
    "common/ground_task.py": GROUNDING,
    "workers/collision.py": ["tests/workers/test_collision.py"] + VALIDATE,
}
"""Modules only the named bugs change."""


TEST_TIMEOUT_S = 90.0
"""The longest one test may run under a mutant (pytest-timeout): clean, every module's whole
test list but the SSP one (96 s, some 40 tests) runs in less."""
MAX_TIMEOUT_S = 150.0
"""The longest a mutant may run before it counts as caught by timeout (the tests' solver
budgets are 60 s: a mutant that makes a solver loop fails one test in about that time)."""


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _make_copy(base: Path, index: int) -> Path:
    """A private copy of the repository (no .git, .venv or results) with ``../shared`` beside
    it, as the tests expect."""
    copy = base / f"w{index}"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(
        ".git", ".venv", "results", "__pycache__", ".hypothesis", "*.egg-info", "stamp.db*"))
    shared = (ROOT.parent / "shared").resolve()
    link = base / "shared"
    if shared.exists() and not link.exists():
        link.symlink_to(shared)
    return copy


def _kill_strays(folder: Path) -> None:
    """SIGKILL every process whose working directory is ``folder`` or inside it (Linux)."""
    inside = str(folder.resolve())
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            where = os.readlink(entry / "cwd")
        except OSError:  # gone meanwhile, or not ours to see
            continue
        if where == inside or where.startswith(inside + os.sep):
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(entry.name), signal.SIGKILL)


def _run_group(cmd: list[str], cwd: Path, env: dict, timeout: float
               ) -> subprocess.CompletedProcess:
    """Run ``cmd`` in its own process group, and kill the whole group when it ends or times
    out: a mutant may leave a test's servers and workers running. Servers a test starts in a
    session of their own (``stamp serve``, as the service tests do) are not in the group, and a
    test killed at the timeout never stops them: every process still working in ``cwd`` (the
    copy) is killed too, or they would slow every later mutant down."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        # Files, not pipes: a leftover process holding a pipe would keep it from ending.
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err, text=True,
                                start_new_session=True)
        try:
            proc.wait(timeout=timeout)
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            _kill_strays(cwd)
        out.seek(0)
        err.seek(0)
        return subprocess.CompletedProcess(cmd, proc.returncode, out.read(), err.read())


def _pytest(copy: Path, tests: list[str], timeout: float) -> tuple[str, float, str]:
    """Run ``tests`` in ``copy``: ``(outcome, seconds, last line)``."""
    # Files and node ids (``file::test``, the covering tests) alike; never an empty list, on
    # which pytest would run the whole suite.
    existing = [t for t in tests if (copy / t.split("::", 1)[0]).exists()]
    if not existing:
        raise SystemExit(f"none of the tests {tests} exists in {copy}")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
           "-o", "addopts=", "-o", f"timeout={TEST_TIMEOUT_S:g}", *existing]
    env = {**os.environ, "CI": "true", "PYTHONDONTWRITEBYTECODE": "1"}
    start = time.perf_counter()
    try:
        done = _run_group(cmd, copy, env, timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - start, f"over {timeout:.0f} s"
    elapsed = time.perf_counter() - start
    lines = [x for x in done.stdout.strip().splitlines() if x.strip()]
    failed = [x for x in lines if x.startswith(("FAILED ", "ERROR "))]
    last = (failed or lines or [done.stderr.strip()[-200:]])[-1 if not failed else 0]
    if done.returncode == 0:
        return "survived", elapsed, last
    if done.returncode == 1:
        return "killed", elapsed, last
    return "error", elapsed, last  # collection errors, interrupted runs: a broken mutant


def _covering_tests(copy: Path, modules: list[str], timeout: float) -> dict[str, dict]:
    """For each of ``modules``, line -> the test node ids that ran it, from one run of its tests
    under coverage with per-test contexts (tests that run the code in another process do not
    show: a line no test runs here is tested with the whole list)."""
    out: dict[str, dict] = {}
    groups: dict[tuple[str, ...], list[str]] = {}
    for module in modules:
        groups.setdefault(tuple(_tests(module)), []).append(module)
    for tests, members in groups.items():
        data_file = copy / ".coverage.mutation"
        packages = sorted({m.split("/")[0] for m in members})
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
               *[f"--cov={p}" for p in packages], "--cov-context=test", "--cov-report=",
               *[t for t in tests if (copy / t.split("::", 1)[0]).exists()]]
        env = {**os.environ, "CI": "true", "COVERAGE_FILE": str(data_file)}
        done = _run_group(cmd, copy, env, timeout)
        if done.returncode != 0:
            raise SystemExit(f"the clean tests of {', '.join(members)} do not pass under "
                             f"coverage: {done.stdout[-500:]}")
        import coverage

        cov = coverage.Coverage(data_file=str(data_file))
        cov.load()
        data = cov.get_data()
        for module in members:
            path = str((copy / module).resolve())
            lines = data.contexts_by_lineno(path) if path in data.measured_files() else {}
            out[module] = {line: sorted({c.rsplit("|", 1)[0] for c in ctx if c})
                           for line, ctx in lines.items()}
        data_file.unlink(missing_ok=True)
    return out


def _coverage_key(module: str) -> str:
    """What a module's coverage map depends on: the module and every test file that runs it."""
    files = sorted({module, *(t.split("::", 1)[0] for t in _tests(module))})
    return hashlib.sha256("".join(f"{f}:{_digest(ROOT / f)}" for f in files
                                  if (ROOT / f).exists()).encode()).hexdigest()[:16]


def _selection(covered: dict, mutant: Mutant) -> list[str]:
    """The tests that ran the mutant's lines (empty: none did in-process)."""
    lines = covered.get(mutant.module, {})
    ids: set[str] = set()
    for line in range(mutant.line, max(mutant.line, mutant.end_line) + 1):
        ids.update(lines.get(line, ()))
    order = {t: i for i, t in enumerate(TESTS[mutant.module])}
    return sorted(ids, key=lambda n: (order.get(n.split("::")[0], len(order)), n))


def _run_one(copy: Path, module: str, mutated: str, tests: list[str],
             timeout: float) -> tuple[str, float, str]:
    target = copy / module
    original = target.read_text()
    target.write_text(mutated)
    try:
        outcome, seconds, last = _pytest(copy, tests, timeout)
    finally:
        target.write_text(original)
    # A mutant that breaks import or collection is caught as surely as a failing test.
    return ("killed" if outcome == "error" else outcome), seconds, last


def _load(resume: bool) -> dict:
    if resume and RESULTS.exists():
        return json.loads(RESULTS.read_text())
    return {"mutants": {}, "named": {}, "baseline": {}}


_SAVING = threading.Lock()
"""Held while the results change and are written: ``--jobs`` runs finish mutants at once."""


def _save(data: dict, key: str | None = None, record: dict | None = None) -> None:
    """Write the results (with ``data["mutants"][key] = record`` first, under the lock)."""
    with _SAVING:
        if key is not None:
            data["mutants"][key] = record
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        tmp = RESULTS.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
        tmp.replace(RESULTS)


def _selected(modules: list[str], sample: int | None, seed: int) -> list[Mutant]:
    """The mutants to test, taken from the modules in turn (a run stopped early has some of
    every module)."""
    per_module = []
    for module in modules:
        found = mutants(module, (ROOT / module).read_text())
        if sample is not None and sample < len(found):
            found = sorted(random.Random(f"{seed}/{module}").sample(found, sample),
                           key=lambda m: m.index)
        per_module.append(found)
    return [m for turn in itertools.zip_longest(*per_module) for m in turn if m is not None]


def _source_line(module: str, line: int) -> str:
    lines = (ROOT / module).read_text().splitlines()
    return lines[line - 1].strip() if 0 < line <= len(lines) else ""


def report(data: dict, modules: list[str]) -> str:
    """The score table, the named bugs and every survivor, as markdown."""
    rows = ["| module | mutants | killed | timeout | survived | equivalent | score |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    survivors = []
    for module in modules:
        digest = _digest(ROOT / module)
        current = {m.id for m in mutants(module, (ROOT / module).read_text())}
        done = [m for m in data["mutants"].values()
                if m["module"] == module and m["id"] in current and m["digest"] == digest]
        if not done:
            continue
        count = {k: sum(1 for m in done if m["outcome"] == k)
                 for k in ("killed", "timeout", "survived")}
        equivalent = sum(1 for m in done if m["id"] in EQUIVALENT)
        score = (count["killed"] + count["timeout"]) / len(done)
        rows.append(f"| `{module}` | {len(done)} | {count['killed']} | {count['timeout']} | "
                    f"{count['survived']} | {equivalent} | {score:.0%} |")
        survivors += [m for m in done if m["outcome"] == "survived"]
    out = ["\n".join(rows), ""]
    if data["named"]:
        out.append("| named bug | module | outcome | caught by |\n|---|---|---|---|")
        for name, r in sorted(data["named"].items()):
            out.append(f"| {name} | `{r['module']}` | {r['outcome']} | {r['last'][:70]} |")
        out.append("")
    if survivors:
        out.append("Survivors:\n")
        for m in sorted(survivors, key=lambda m: (m["module"], m["line"])):
            why = EQUIVALENT.get(m["id"])
            note = f" (equivalent: {why})" if why else ""
            out.append(f"- `{m['module']}:{m['line']}` {m['detail']}: "
                       f"`{_source_line(m['module'], m['line'])[:80]}`{note}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", nargs="+", default=[*TESTS, *NAMED_ONLY_TESTS],
                        help="modules to mutate (the named bugs: those in these modules)")
    parser.add_argument("--sample", type=int, default=None, help="mutants per module")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=1, help="mutants tested at once")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per mutant (default: 3 x the clean run + 30)")
    parser.add_argument("--named-only", action="store_true")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--retest-survivors", action="store_true",
                        help="test the survivors of earlier runs again (after new tests)")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in TESTS and m not in NAMED_ONLY_TESTS]
    if unknown:
        parser.error(f"no tests listed for {', '.join(unknown)} (see TESTS)")
    data = _load(args.resume or args.report_only)
    if args.report_only:
        print(report(data, args.modules))
        return 0
    base = Path(tempfile.mkdtemp(prefix="stamp-mutation-"))
    try:
        copies = [_make_copy(base, i) for i in range(max(1, args.jobs))]
        _run(args, data, copies)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    print(report(data, args.modules))
    return 0


def _tests(module: str) -> list[str]:
    return TESTS.get(module) or NAMED_ONLY_TESTS[module]


def _run(args: argparse.Namespace, data: dict, copies: list[Path]) -> None:
    timeouts: dict[str, float] = {}

    def limit(module: str) -> float:
        """Seconds a mutant of ``module`` may take: from the clean tests' time, measured once
        per version of the module."""
        if module not in timeouts:
            key = f"{module}@{_digest(ROOT / module)}"
            base = data["baseline"].get(key)
            if base is None:
                outcome, seconds, last = _pytest(copies[0], _tests(module), 3600)
                if outcome != "survived":
                    raise SystemExit(f"the clean tests of {module} do not pass: {last}")
                base = data["baseline"][key] = round(seconds, 1)
                _save(data)
                print(f"{module}: clean tests {base:.0f} s", flush=True)
            # The clean time is measured alone; ``--jobs`` runs share the cores, and a mutant
            # killed only by the last test of its list must still finish inside the limit.
            load = max(1, min(args.jobs, os.cpu_count() or 1))
            timeouts[module] = args.timeout or load * min(2 * base + 30, MAX_TIMEOUT_S)
        return timeouts[module]

    for named in NAMED:
        if named.module not in args.modules:
            continue
        digest = _digest(ROOT / named.module)
        if data["named"].get(named.name, {}).get("digest") == digest:
            continue
        source = (ROOT / named.module).read_text()
        if source.count(named.old) != 1:
            raise SystemExit(f"named bug {named.name!r}: its text is not once in {named.module}")
        outcome, seconds, last = _run_one(copies[0], named.module,
                                          source.replace(named.old, named.new),
                                          _tests(named.module), limit(named.module))
        data["named"][named.name] = {"module": named.module, "outcome": outcome,
                                     "seconds": round(seconds, 1), "last": last,
                                     "digest": digest}
        _save(data)
        print(f"named: {named.name}: {outcome} ({last})", flush=True)
    if args.named_only:
        return
    modules = [m for m in args.modules if m in TESTS]
    digests = {m: _digest(ROOT / m) for m in modules}
    def done(m: Mutant) -> bool:
        seen = data["mutants"].get(m.id, {})
        return seen.get("digest") == digests[m.module] and not (
            args.retest_survivors and seen.get("outcome") == "survived")

    if args.retest_survivors:  # the survivors alone, whichever sample they came from
        survivors = {m["id"] for m in data["mutants"].values() if m["outcome"] == "survived"}
        todo = [m for module in modules for m in mutants(module, (ROOT / module).read_text())
                if m.id in survivors and not done(m)]
    else:
        todo = [m for m in _selected(modules, args.sample, args.seed) if not done(m)]
    for module in modules:
        limit(module)
    free = list(copies)

    covered = {}
    cache = data.setdefault("coverage", {})
    needed = sorted({m.module for m in todo})
    stale = [m for m in needed if cache.get(m, {}).get("key") != _coverage_key(m)]
    if stale:
        for module, lines in _covering_tests(copies[0], stale, 3600).items():
            cache[module] = {"key": _coverage_key(module), "lines": lines}
        _save(data)
    for module in needed:
        covered[module] = {int(k): v for k, v in cache[module]["lines"].items()}

    def test(mutant: Mutant) -> None:
        copy = free.pop()
        try:
            source = (ROOT / mutant.module).read_text()
            mutated = apply(source, mutant)
            selected = _selection(covered, mutant)
            outcome, seconds, last = "survived", 0.0, ""
            if selected:  # the tests that run the line first; a survivor meets all of them
                outcome, seconds, last = _run_one(copy, mutant.module, mutated, selected,
                                                  timeouts[mutant.module])
            if outcome == "survived":
                outcome, more, last = _run_one(copy, mutant.module, mutated,
                                               TESTS[mutant.module], timeouts[mutant.module])
                seconds += more
        finally:
            free.append(copy)
        _save(data, mutant.id, {**asdict(mutant), "id": mutant.id, "outcome": outcome,
                                "seconds": round(seconds, 1), "last": last,
                                "selected": len(selected), "digest": digests[mutant.module]})
        print(f"{mutant.id} {mutant.detail}: {outcome} ({seconds:.0f} s)", flush=True)

    with ThreadPoolExecutor(max_workers=len(copies)) as pool:
        list(pool.map(test, todo))


if __name__ == "__main__":
    sys.exit(main())
