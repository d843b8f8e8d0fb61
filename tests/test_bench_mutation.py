"""The mutation benchmark's operators (``bench/mutation_ops.py``) on a function whose mutants
are listed by hand: what is mutated, what is left alone, and what each mutant reads; and the
harness's clean-up of what a mutant's tests leave running."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from mutation_ops import apply, mutants  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

SOURCE = '''
from dataclasses import dataclass


@dataclass(frozen=True)
class Box:
    size: int | None = None


def small(x: int | None) -> bool:
    """Whether x is small."""
    log.info("asked %d", x)
    assert x is not None
    return x < 1 and not x
'''


def test_every_site_and_nothing_else_is_mutated():
    found = [(m.line, m.kind, m.detail) for m in mutants("m.py", SOURCE)]
    # The decorator's flag, the type unions, the docstring, the log call and the assert are
    # left alone; the return line has five sites.
    assert found == [
        (14, "return-none", "return value -> return None"),
        (14, "boolop", "and -> or"),
        (14, "compare0", "< -> <="),
        (14, "const", "1 -> 2"),
        (14, "unary", "drop not"),
    ]


def test_each_mutant_reads_as_its_change():
    texts = [apply(SOURCE, m).splitlines()[-1].strip() for m in mutants("m.py", SOURCE)]
    assert texts == ["return None", "return x < 1 or not x", "return x <= 1 and (not x)",
                     "return x < 2 and (not x)", "return x < 1 and x"]


def test_a_server_left_behind_in_its_own_session_is_killed_with_the_mutants_run(tmp_path):
    """``stamp serve`` as a service test starts it (a session of its own, out of the test run's
    process group) survives a test killed at its timeout; the harness kills it by its working
    directory, and nothing working elsewhere."""
    import subprocess
    import time

    import mutation

    copy = tmp_path / "copy"
    (copy / "tests").mkdir(parents=True)
    inside = subprocess.Popen(["sleep", "60"], cwd=copy / "tests", start_new_session=True)
    outside = subprocess.Popen(["sleep", "60"], cwd=tmp_path, start_new_session=True)
    try:
        done = mutation._run_group(["true"], copy, {}, timeout=30)
        assert done.returncode == 0
        assert inside.wait(timeout=10) == -9
        time.sleep(0.2)
        assert outside.poll() is None
    finally:
        for process in (inside, outside):
            process.kill()
            process.wait()


def test_a_mutants_covering_tests_run_alone_by_node_id(tmp_path):
    """The covering tests are node ids (``file::test``): they run as such, not the whole suite
    (pytest with no path left runs every test it finds)."""
    import mutation

    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_two.py").write_text(
        "def test_passes():\n    pass\n\n\ndef test_fails():\n    assert False\n")
    outcome, _, last = mutation._pytest(tmp_path, ["tests/test_two.py::test_passes"], 60)
    assert outcome == "survived", last
    outcome, _, _ = mutation._pytest(tmp_path, ["tests/test_two.py"], 60)
    assert outcome == "killed"


def test_every_equivalent_names_a_mutant_of_the_code_as_it_is():
    """An id in EQUIVALENT is ``module:line:col:kind``: once the code moves it may name no
    mutant, or another one. Each must name a mutant of the module now (move the entry with the
    code, or drop it with the code)."""
    from mutation_cases import EQUIVALENT

    ids: dict[str, set[str]] = {}
    for key in EQUIVALENT:
        module = key.rsplit(":", 3)[0]
        if module not in ids:
            ids[module] = {m.id for m in mutants(module, (ROOT / module).read_text())}
    assert [k for k in EQUIVALENT if k not in ids[k.rsplit(":", 3)[0]]] == []


def test_every_named_bug_names_one_line_of_the_code_as_it_is():
    """A named bug replaces a text that must occur exactly once in its module (the harness
    refuses to run otherwise): move it with the code."""
    from mutation_cases import NAMED

    for bug in NAMED:
        assert (ROOT / bug.module).read_text().count(bug.old) == 1, bug.name


def test_results_saved_from_many_threads_at_once_all_land(tmp_path, monkeypatch):
    """``--jobs`` runs finish mutants at once: every record is in the file, and no save
    trips over another's temporary file."""
    import json
    from concurrent.futures import ThreadPoolExecutor

    import mutation

    monkeypatch.setattr(mutation, "RESULTS", tmp_path / "results" / "mutation.json")
    data = {"mutants": {}, "named": {}, "baseline": {}}
    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(lambda i: mutation._save(data, f"m{i}", {"i": i}), range(200)))
    assert json.loads(mutation.RESULTS.read_text())["mutants"] == {
        f"m{i}": {"i": i} for i in range(200)}
