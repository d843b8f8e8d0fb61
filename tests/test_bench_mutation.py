"""The mutation benchmark's operators (``bench/mutation_ops.py``) on a function whose mutants
are listed by hand: what is mutated, what is left alone, and what each mutant reads."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from mutation_ops import apply, mutants  # noqa: E402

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
