"""``bench/paper.py --quick``: the results document is generated from a real run, every row of
the paper's table is in it (those not run saying so), with the figure and the baseline."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_ROWS = ("Cluttered-15", "Cluttered-20", "Cluttered-25", "Aircraft Inspection", "3π",
              "Tower-12", "Twisted-Tower-12", "Setting up a dining table", "Find the can")
"""The rows of the paper's table, in its order."""


@pytest.mark.slow
def test_the_quick_run_writes_the_document(tmp_path):
    out = tmp_path / "results.md"
    run = subprocess.run([sys.executable, str(ROOT / "bench" / "paper.py"), "--quick", "--out",
                          str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    doc = out.read_text()
    table = doc.split("## The table")[1].split("## ")[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    assert [r.split(" | ")[0].removeprefix("| ") for r in rows[1:]] == list(PAPER_ROWS)
    for row in rows[1:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        if cells[0] in ("Setting up a dining table", "Find the can"):
            assert cells[1] == "100", row  # solved in every seed
            assert re.fullmatch(r"[\d.]+%", cells[6]), row
        else:
            assert cells[1] == "not run (--quick)", row
    assert (tmp_path / "images" / "paper-anytime.png").stat().st_size > 10_000
    assert "3 seeds per cell" in doc and "at commit " in doc
    baseline = doc.split("## The determinization baseline")[1]
    # The most-likely replanner piles four items on the tray: 0.8^4; stamp's policy never does.
    assert "| dining_table | dining-table | 0.4096 |" in baseline
    assert re.search(r"\| dining_table \| dining-table \| 0\.4096 \| [\d.]+ \| 1\.0000 \|",
                     baseline)
    t80 = doc.split("## Anytime coverage")[1].split("## ")[0]
    assert t80.count("| p/c |") == t80.count("| random |") == 4
