"""SSP benchmark: ``stamp ssp`` side by side with scikit-decide's LRTDP on PPDDL problems.

What: for every problem of a set of IPPC PPDDL files, run our solver
(``python -m cli ssp DOMAIN PROBLEM --json``) and the reference
(scikit-decide 1.1.1's LRTDP on its plado-based PPDDL domain, driven by
``bench/skdecide_ref``), each in its own subprocess with a time limit, ``--repeat`` times.
Print one table, and write ``bench/results/ssp.md``, ``bench/results/ssp.json`` and, if
matplotlib is importable, ``bench/results/ssp.png`` (times, log scale).

Why: one run that measures both solvers on the same files, the same machine and the same
cost model (every action costs 1; dead ends are penalised, 500 for the reference) is the
fair comparison, and the reference's value checks ours. A solver that hangs, crashes or
does not support a problem yet is recorded as ``timeout`` / ``error`` in its row; the
benchmark goes on.

Usage::

    .venv/bin/python bench/ssp.py                       # default problem set
    .venv/bin/python bench/ssp.py --problems ippc2008/triangle-tireworld/p01 --repeat 3
    .venv/bin/python bench/ssp.py --solvers skdecide --timeout 60
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import resource
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO / "bench" / "results"
if str(REPO / "bench") not in sys.path:
    sys.path.insert(0, str(REPO / "bench"))
from skdecide_ref.pddl_files import split_for_plado  # noqa: E402  (needs bench/ on the path)

DEFAULT_PROBLEMS: tuple[str, ...] = (
    "ippc2008/triangle-tireworld/p01",
    "ippc2008/triangle-tireworld/p02",
    "ippc2008/triangle-tireworld/p03",
    "ippc2008/triangle-tireworld/p04",
    "ippc2006/tireworld/p01",
    "ippc2006/tireworld/p02",
    "ippc2006/tireworld/p03",
    "ippc2008/ex-blocksworld/p01",
    "ippc2008/ex-blocksworld/p02",
    "ippc2006/blocksworld/p01",
)

STAMP = "stamp"
SKDECIDE = "skdecide-lrtdp"
SOLVER_KEYS = {"stamp": STAMP, "skdecide": SKDECIDE}
DEFAULT_TIMEOUT_S = {STAMP: 120.0, SKDECIDE: 300.0}
STAMP_EXIT_TIMEOUT = 3  # cli.main: a time limit reached
# The keys both solvers print in their JSON line.
CORE_KEYS = ("goal_probability", "expected_cost", "states_expanded", "time_s", "policy_size")


@dataclass(frozen=True)
class Problem:
    """One benchmark problem: its id (``ippc2008/triangle-tireworld/p01``) and files."""

    id: str
    domain: Path  # the folder's domain.pddl, or the problem file itself if it embeds it
    problem: Path
    optimum: float | None = None  # min expected cost from shared/ppddl/README.md, if known
    # What the solvers are given: by default a normalised pair (see prepare_files).
    solver_domain: Path | None = None
    solver_problem: Path | None = None


@dataclass
class RunResult:
    """One run of one solver on one problem (one subprocess)."""

    problem: str
    solver: str
    status: str  # ok | unconverged | timeout | error
    goal_probability: float | None = None
    expected_cost: float | None = None
    states_expanded: int | None = None
    time_s: float | None = None  # the solver's own time (parse + solve)
    policy_size: int | None = None
    wall_s: float = 0.0  # the whole subprocess, interpreter start included
    returncode: int | None = None
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Row:
    """One line of the table: one solver on one problem, aggregated over the repeats."""

    problem: str
    solver: str
    status: str
    runs: int  # runs made (fewer than --repeat if one failed)
    goal_probability: float | None
    expected_cost: float | None
    optimum: float | None
    states_expanded: float | None  # median
    time_s: float | None  # median of the solver's own times
    wall_s: float | None  # median
    policy_size: int | None
    ratio: float | None = None  # reference time / our time (on our rows)
    ratio_text: str = ""  # also says ">x" / "<x" when one side timed out
    agree: str | None = None  # on our rows: "yes" / "P only" / "NO" vs the reference
    error: str | None = None
    times_s: list[float] = field(default_factory=list)


# --------------------------------------------------------------------------- problems


def default_ppddl_root() -> Path:
    """``../shared/ppddl`` next to the repo (or /work/shared/ppddl)."""
    for cand in (REPO.parent / "shared" / "ppddl", Path("/work/shared/ppddl")):
        if cand.is_dir():
            return cand
    return REPO.parent / "shared" / "ppddl"


def read_optima(root: Path) -> dict[str, float]:
    """Reference min expected costs from the table in ``shared/ppddl/README.md``."""
    readme = root / "README.md"
    if not readme.is_file():
        return {}
    optima: dict[str, float] = {}
    row = re.compile(r"^\|\s*([\w./-]+/p\d+)\s*\|[^|]*\|[^|]*\|\s*([0-9.]+)\s*\|\s*$")
    for line in readme.read_text().splitlines():
        m = row.match(line.strip())
        if m:
            optima[m.group(1)] = float(m.group(2))
    return optima


def resolve_problem(spec: str, root: Path, optima: dict[str, float]) -> Problem:
    """Turn ``ippc2008/triangle-tireworld/p01`` (``.pddl`` optional; or a path) into files."""
    path = Path(spec)
    if not path.suffix:
        path = path.with_suffix(".pddl")
    if not path.is_absolute() and not path.exists():
        path = root / path
    if not path.is_file():
        raise FileNotFoundError(f"problem {spec!r}: no file {path}")
    domain = path.parent / "domain.pddl"
    if not domain.is_file():
        domain = path  # the problem file embeds its domain
    try:
        pid = path.resolve().relative_to(root.resolve()).with_suffix("").as_posix()
    except ValueError:
        pid = spec
    return Problem(id=pid, domain=domain, problem=path, optimum=optima.get(pid))


def prepare_files(prob: Problem, workdir: Path, mode: str) -> Problem:
    """Choose the two files both solvers get.

    ``mode == "split"`` (default): one file with the domain, one with the problem alone
    (:func:`skdecide_ref.pddl_files.split_for_plado`). Why: several IPPC problem files embed
    a domain that differs from the folder's domain.pddl (ippc2008/ex-blocksworld: the
    embedded one lacks ``(not (= ?b1 ?b2))`` in put-on-block, the famous "put a block on
    itself" bug), and solvers disagree about which one wins; with the split pair both solve
    the same MDP (the folder's domain.pddl). ``mode == "original"``: the files as they are.
    """
    if mode == "split":
        try:
            d, p = split_for_plado(prob.domain, prob.problem, workdir / prob.id.replace("/", "__"))
            return replace(prob, solver_domain=d, solver_problem=p)
        except (OSError, ValueError) as e:
            print(f"warning: {prob.id}: cannot split ({e}); giving the solvers the original files",
                  file=sys.stderr)
    return replace(prob, solver_domain=prob.domain, solver_problem=prob.problem)


# --------------------------------------------------------------------------- running


def _limit_memory(limit_gb: float) -> None:
    """Child-side: cap the address space so a blow-up fails the run, not the machine."""
    if limit_gb > 0:
        lim = int(limit_gb * 1024**3)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))


def run_subprocess(
    cmd: list[str], timeout_s: float, env: dict[str, str], memory_gb: float
) -> tuple[str, str, str, int | None, float]:
    """Run ``cmd`` in its own process group; return (status, stdout, stderr, rc, wall).

    On timeout the whole group (the child and anything it started) is killed.
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=(lambda: _limit_memory(memory_gb)) if memory_gb > 0 else None,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
        status = "done"
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        out, err = proc.communicate()
        status = "timeout"
    return status, out, err, proc.returncode, time.perf_counter() - t0


def last_json_line(text: str) -> dict[str, Any] | None:
    """The JSON object on the last non-empty line of ``text``, if there is one."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if not line:
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            return None
        return obj if isinstance(obj, dict) else None
    return None


def _error_summary(stderr: str, stdout: str, rc: int | None, memory_gb: float) -> str:
    """A one-line reason for a failed run (last traceback line, signal, or memory)."""
    lines = [ln.strip() for ln in (stderr or "").splitlines() if ln.strip()]
    lines = [ln for ln in lines if "] [info] " not in ln]  # scikit-decide's C++ log lines
    text = "\n".join(lines)
    if "MemoryError" in text or "bad_alloc" in text:
        return f"out of memory (limit {memory_gb:g} GB)"
    if lines:
        return lines[-1][:300]
    if rc is not None and rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    out = [ln.strip() for ln in (stdout or "").splitlines() if ln.strip()]
    return (out[-1][:300] if out else f"exit code {rc}") or f"exit code {rc}"


def solver_command(solver: str, prob: Problem, args: argparse.Namespace) -> list[str]:
    """The command line that runs ``solver`` on ``prob``."""
    if solver == STAMP:
        cmd = [args.python, "-m", "cli", "ssp", str(prob.solver_domain), str(prob.solver_problem)]
        if args.horizon is not None:
            cmd += ["--horizon", str(args.horizon)]
        return cmd + ["--json"]
    if solver == SKDECIDE:
        cmd = [args.python, "-m", "skdecide_ref", str(prob.solver_domain), str(prob.solver_problem), "--json"]
        cmd += ["--dead-end-cost", str(args.dead_end_cost), "--epsilon", str(args.skd_epsilon)]
        cmd += ["--heuristic", args.skd_heuristic]
        if args.skd_no_eval:
            cmd.append("--no-eval")
        if args.skd_no_fix_plado:
            cmd.append("--no-fix-plado")
        return cmd
    raise ValueError(f"unknown solver {solver!r}")


def solver_env(solver: str) -> dict[str, str]:
    """Environment of a solver's subprocess (``bench/`` on the path for the reference)."""
    env = dict(os.environ)
    if solver == SKDECIDE:
        bench = str(REPO / "bench")
        env["PYTHONPATH"] = bench + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_once(solver: str, prob: Problem, args: argparse.Namespace, timeout_s: float) -> RunResult:
    """Run ``solver`` on ``prob`` once, in a subprocess, and parse its JSON line."""
    cmd = solver_command(solver, prob, args)
    status, out, err, rc, wall = run_subprocess(cmd, timeout_s, solver_env(solver), args.memory_gb)
    res = RunResult(problem=prob.id, solver=solver, status="error", wall_s=wall, returncode=rc)
    if status == "timeout":
        res.status = "timeout"
        res.error = f"no answer within {timeout_s:g} s"
        return res
    obj = last_json_line(out)
    if solver == STAMP and rc == STAMP_EXIT_TIMEOUT:
        res.status = "timeout"
        res.error = "stamp gave up (exit code 3): " + _error_summary(err, out, rc, args.memory_gb)
        return res
    if rc != 0 or obj is None:
        res.error = _error_summary(err, out, rc, args.memory_gb)
        if rc == 0 and obj is None:
            res.error = "no JSON object on the last stdout line: " + res.error
        return res
    res.status = str(obj.get("status", "ok"))
    res.goal_probability = _num(obj.get("goal_probability"))
    res.expected_cost = _num(obj.get("expected_cost"))
    states = _num(obj.get("states_expanded"))
    res.states_expanded = int(states) if states is not None else None
    res.time_s = _num(obj.get("time_s"))
    size = _num(obj.get("policy_size"))
    res.policy_size = int(size) if size is not None else None
    res.extra = {k: v for k, v in obj.items() if k not in CORE_KEYS and k != "status"}
    return res


def _num(x: Any) -> float | None:
    """``x`` as a float, or None for missing / non-numeric / non-finite values."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if v == v and v not in (float("inf"), float("-inf")) else None


# --------------------------------------------------------------------------- aggregation


def aggregate(prob: Problem, solver: str, runs: list[RunResult]) -> Row:
    """Medians over the ok runs; the status of the first failed run if any failed."""
    ok = [r for r in runs if r.status in ("ok", "unconverged")]
    bad = [r for r in runs if r not in ok]
    first = ok[0] if ok else runs[0]
    status = bad[0].status if bad else ("unconverged" if any(r.status == "unconverged" for r in ok) else "ok")
    med = lambda xs: statistics.median(xs) if xs else None  # noqa: E731
    times = [r.time_s if r.time_s is not None else r.wall_s for r in ok]
    states = [r.states_expanded for r in ok if r.states_expanded is not None]
    return Row(
        problem=prob.id,
        solver=solver,
        status=status,
        runs=len(runs),
        goal_probability=first.goal_probability if ok else None,
        expected_cost=first.expected_cost if ok else None,
        optimum=prob.optimum,
        states_expanded=med(states),
        time_s=med(times),
        wall_s=med([r.wall_s for r in ok]),
        policy_size=first.policy_size if ok else None,
        error=bad[0].error if bad else None,
        times_s=times,
    )


def _close(a: float | None, b: float | None, rel: float) -> bool:
    return a is not None and b is not None and abs(a - b) <= rel * max(1.0, abs(a), abs(b))


def results_agree(ours: Row, ref: Row) -> str | None:
    """``yes``: same goal probability (1e-6) and expected cost (0.1 %) as the reference;
    ``P only``: same goal probability below 1 but another cost (legitimate: among the
    policies of maximal goal probability LRTDP minimises cost *with* the dead-end penalty,
    not the cost up to hopeless states); ``NO`` otherwise; None if either has no result."""
    if ours.goal_probability is None or ref.goal_probability is None:
        return None
    if not _close(ours.goal_probability, ref.goal_probability, 1e-6):
        return "NO"
    if _close(ours.expected_cost, ref.expected_cost, 1e-3):
        return "yes"
    return "P only" if ours.goal_probability < 1 - 1e-9 else "NO"


def add_ratios(rows: list[Row], timeouts: dict[str, float]) -> None:
    """On our rows: reference time / our time (``>x`` or ``<x`` when one side timed out),
    and whether the results agree."""
    by = {(r.problem, r.solver): r for r in rows}
    for r in rows:
        if r.solver != STAMP:
            continue
        ref = by.get((r.problem, SKDECIDE))
        if ref is None:
            continue
        r.agree = results_agree(r, ref)
        ours_ok = r.status == "ok" and r.time_s
        ref_ok = ref.status == "ok" and ref.time_s
        if ours_ok and ref_ok:
            r.ratio = ref.time_s / r.time_s
            r.ratio_text = f"{r.ratio:.3g}"
        elif ours_ok and ref.status == "timeout":
            r.ratio_text = f">{timeouts[SKDECIDE] / r.time_s:.3g}"
        elif ref_ok and r.status == "timeout":
            r.ratio_text = f"<{ref.time_s / timeouts[STAMP]:.3g}"


# --------------------------------------------------------------------------- output

COLUMNS = (
    "problem", "solver", "status", "goal_prob", "expected_cost", "optimum",
    "states_expanded", "policy_size", "time_s", "ref/ours", "agree",
)


def _fmt(x: float | None, digits: int = 6) -> str:
    if x is None:
        return "-"
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.{digits}g}"


def row_cells(r: Row) -> list[str]:
    """The table cells of one row."""
    cost = _fmt(r.expected_cost, 8)
    if r.expected_cost is not None and r.optimum is not None:
        cost += " =" if abs(r.expected_cost - r.optimum) <= 1e-3 * max(1.0, r.optimum) else " !="
    status = r.status if r.runs <= 1 else f"{r.status} ({r.runs})"
    return [
        r.problem, r.solver, status, _fmt(r.goal_probability, 6), cost, _fmt(r.optimum, 8),
        _fmt(r.states_expanded), _fmt(r.policy_size), _fmt(r.time_s, 4), r.ratio_text or "-",
        r.agree or "-",
    ]


def text_table(rows: list[Row]) -> str:
    """An aligned plain-text table (what is printed to stdout)."""
    cells = [list(COLUMNS)] + [row_cells(r) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    lines = []
    for k, c in enumerate(cells):
        lines.append("  ".join(v.ljust(w) for v, w in zip(c, widths)).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: list[Row]) -> str:
    """The same table in Markdown."""
    out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in row_cells(r)) + " |")
    return "\n".join(out)


def environment_info(args: argparse.Namespace) -> dict[str, Any]:
    """Machine, versions and settings, so a results file says what produced it."""
    from importlib import metadata

    versions = {}
    for pkg in ("scikit-decide", "plado", "stamp"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        commit = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, timeout=10,
        ).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "host": platform.node(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "git_commit": commit,
        "versions": versions,
        "settings": {
            "repeat": args.repeat,
            "timeouts_s": args.timeouts,
            "memory_gb": args.memory_gb,
            "horizon": args.horizon,
            "dead_end_cost": args.dead_end_cost,
            "skd_epsilon": args.skd_epsilon,
            "skd_heuristic": args.skd_heuristic,
            "skd_fix_plado": not args.skd_no_fix_plado,
            "files": args.files,
        },
        "argv": args.argv,
    }


def write_markdown(path: Path, rows: list[Row], info: dict[str, Any]) -> None:
    """``ssp.md``: the table, what the columns mean, and the failures."""
    s = info["settings"]
    lines = [
        "# SSP benchmark: stamp vs scikit-decide LRTDP",
        "",
        f"{info['date']} on {info['host']} ({info['cpus']} CPUs, Python {info['python']}), "
        f"commit {info['git_commit']}, scikit-decide {info['versions']['scikit-decide']}, "
        f"plado {info['versions']['plado']}.",
        f"Repeats {s['repeat']} (medians), time limits {s['timeouts_s']} s, "
        f"dead-end cost {s['dead_end_cost']:g} (reference), LRTDP epsilon {s['skd_epsilon']:g}, "
        f"heuristic {s['skd_heuristic']}, plado patch {'on' if s['skd_fix_plado'] else 'off'}.",
        "",
        markdown_table(rows),
        "",
        "time_s: the solver's own time (parse + solve; for the reference without imports and "
        "without the policy evaluation). ref/ours: reference time / our time (>1: we are faster). "
        "`=` / `!=`: expected_cost matches the optimum of shared/ppddl/README.md within 0.1%. "
        "agree: our goal probability and expected cost match the reference's (1e-6, 0.1%); "
        "`P only`: same goal probability below 1, other cost. "
        "The reference's goal_prob and expected_cost are those of LRTDP's greedy policy, "
        "evaluated exactly: cost until the goal or a state from which the policy cannot reach "
        "it. LRTDP's own value (dead-end cost 500 times the failure probability included) is "
        "`value` in ssp.json. Both solvers get the same two files: the folder's domain.pddl "
        "and the problem alone (`--files`). The reference runs with a patch of plado 0.1.6's "
        "outcome bug for conditional probabilistic effects unless `--skd-no-fix-plado`.",
    ]
    failures = [r for r in rows if r.error]
    if failures:
        lines += ["", "## Failures", ""]
        lines += [f"- {r.problem} / {r.solver}: {r.status}: {r.error}" for r in failures]
    path.write_text("\n".join(lines) + "\n")


def write_figure(path: Path, rows: list[Row], timeouts: dict[str, float]) -> str:
    """``ssp.png``: grouped bars of times per problem, log scale. Returns a status message."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not importable: no figure (pip install matplotlib)"
    problems = list(dict.fromkeys(r.problem for r in rows))
    solvers = list(dict.fromkeys(r.solver for r in rows))
    by = {(r.problem, r.solver): r for r in rows}
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(problems) + 2), 5.0))
    width = 0.8 / max(1, len(solvers))
    colors = {STAMP: "tab:blue", SKDECIDE: "tab:orange"}
    ok_times = [r.time_s for r in rows if r.status == "ok" and r.time_s]
    floor = min(ok_times + [1.0]) / 3
    from matplotlib.patches import Patch

    for k, solver in enumerate(solvers):
        for i, p in enumerate(problems):
            r = by.get((p, solver))
            if r is None:
                continue
            x = i + (k - (len(solvers) - 1) / 2) * width
            if r.status in ("ok", "unconverged") and r.time_s:
                ax.bar(x, r.time_s, width, color=colors.get(solver),
                       hatch="//" if r.status == "unconverged" else None)
            elif r.status == "timeout":
                ax.bar(x, timeouts[solver], width, color="none", edgecolor=colors.get(solver),
                       hatch="xx")
                ax.text(x, timeouts[solver], "timeout", rotation=90, ha="center", va="bottom", fontsize=7)
            else:
                ax.bar(x, floor, width, color="lightgray")
                ax.text(x, floor, r.status, rotation=90, ha="center", va="bottom", fontsize=7)
    ax.set_yscale("log")
    ax.set_xticks(range(len(problems)))
    ax.set_xticklabels([p.removeprefix("ippc") for p in problems], fontsize=7, rotation=30, ha="right")
    ax.set_ylabel("time (s, log scale)")
    ax.set_title("SSP solve time: stamp vs scikit-decide LRTDP")
    handles = [Patch(color=colors.get(s_), label=s_) for s_ in solvers]
    statuses = {r.status for r in rows}
    if "timeout" in statuses:
        handles.append(Patch(facecolor="none", edgecolor="gray", hatch="xx", label="timeout (at the limit)"))
    if "unconverged" in statuses:
        handles.append(Patch(facecolor="white", edgecolor="gray", hatch="//", label="unconverged"))
    if statuses - {"ok", "timeout", "unconverged"}:
        handles.append(Patch(color="lightgray", label="error"))
    ax.legend(handles=handles, fontsize=8)
    tops = [r.time_s or 0.0 for r in rows] + [timeouts[r.solver] for r in rows if r.status == "timeout"]
    ax.set_ylim(bottom=floor * 0.7, top=max(tops + [1.0]) * 4)
    ax.grid(axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"


# --------------------------------------------------------------------------- main


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options (see ``--help``)."""
    ap = argparse.ArgumentParser(
        description="Run stamp's SSP solver and scikit-decide's LRTDP on the same PPDDL problems.",
    )
    ap.add_argument("--problems", nargs="+", default=list(DEFAULT_PROBLEMS), metavar="P",
                    help="problem ids relative to --ppddl-root (e.g. ippc2008/triangle-tireworld/p01) "
                         "or paths to problem files (default: %(default)s)")
    ap.add_argument("--ppddl-root", type=Path, default=default_ppddl_root(),
                    help="folder of the PPDDL files (default: %(default)s)")
    ap.add_argument("--solvers", default="stamp,skdecide",
                    help="comma-separated subset of: stamp, skdecide (default: %(default)s)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="time limit in seconds for every solver run (default: 120 for stamp, "
                         "300 for scikit-decide)")
    ap.add_argument("--timeout-stamp", type=float, default=None, help="overrides --timeout for stamp")
    ap.add_argument("--timeout-skdecide", type=float, default=None,
                    help="overrides --timeout for scikit-decide")
    ap.add_argument("--repeat", type=int, default=1, help="runs per (problem, solver); medians")
    ap.add_argument("--horizon", type=int, default=None, help="passed to stamp ssp --horizon")
    ap.add_argument("--memory-gb", type=float, default=16.0,
                    help="address-space limit per solver process in GB, 0 for none (default: 16)")
    ap.add_argument("--dead-end-cost", type=float, default=500.0,
                    help="reference: value of a dead end (terminal_value and heuristic)")
    ap.add_argument("--skd-epsilon", type=float, default=1e-4, help="reference: LRTDP epsilon")
    ap.add_argument("--skd-heuristic", choices=["zero", "deadend"], default="zero",
                    help="reference: zero (default) or deadend = dead-end cost at non-goal terminal "
                         "states, else 0 (same values, 20-40%% slower: terminal_value already covers them)")
    ap.add_argument("--skd-no-eval", action="store_true",
                    help="reference: skip the policy evaluation (no goal_probability)")
    ap.add_argument("--skd-no-fix-plado", action="store_true",
                    help="reference: do not patch plado 0.1.6's outcome bug for conditional "
                         "probabilistic effects (bench/skdecide_ref/plado_fix.py)")
    ap.add_argument("--files", choices=["split", "original"], default="split",
                    help="what both solvers get: split = the domain (the folder's domain.pddl) and "
                         "the problem alone, in two temp files; original = the files as they are "
                         "(default: %(default)s)")
    ap.add_argument("--python", default=sys.executable,
                    help="interpreter for the solver subprocesses (default: this one)")
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="results folder (default: bench/results)")
    args = ap.parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]
    names = [s.strip() for s in args.solvers.split(",") if s.strip()]
    unknown = [s for s in names if s not in SOLVER_KEYS]
    if unknown or not names:
        ap.error(f"--solvers: unknown {unknown}; choose from {sorted(SOLVER_KEYS)}")
    args.solver_list = [SOLVER_KEYS[s] for s in names]
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    args.timeouts = {
        STAMP: args.timeout_stamp or args.timeout or DEFAULT_TIMEOUT_S[STAMP],
        SKDECIDE: args.timeout_skdecide or args.timeout or DEFAULT_TIMEOUT_S[SKDECIDE],
    }
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table; write ssp.md, ssp.json and ssp.png. Exit code 0
    unless the arguments are wrong (solver failures are results, not errors)."""
    args = parse_args(argv)
    optima = read_optima(args.ppddl_root)
    try:
        problems = [resolve_problem(p, args.ppddl_root, optima) for p in args.problems]
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="stamp-bench-ssp-") as tmp:
        problems = [prepare_files(p, Path(tmp), args.files) for p in problems]
        rows, all_runs = run_all(problems, args)
    add_ratios(rows, args.timeouts)

    print(text_table(rows))
    args.out.mkdir(parents=True, exist_ok=True)
    info = environment_info(args)
    write_markdown(args.out / "ssp.md", rows, info)
    (args.out / "ssp.json").write_text(json.dumps(
        {"info": info, "rows": [asdict(r) for r in rows], "runs": [asdict(r) for r in all_runs]},
        indent=2,
    ) + "\n")
    msg = write_figure(args.out / "ssp.png", rows, args.timeouts)
    print(f"\nwrote {args.out / 'ssp.md'}, {args.out / 'ssp.json'}; {msg}")
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, __file__, *args.argv]))
    return 0


def run_all(problems: list[Problem], args: argparse.Namespace) -> tuple[list[Row], list[RunResult]]:
    """Every (problem, solver) pair ``--repeat`` times, progress on stderr."""
    all_runs: list[RunResult] = []
    rows: list[Row] = []
    total = len(problems) * len(args.solver_list)
    k = 0
    for prob in problems:
        for solver in args.solver_list:
            k += 1
            runs: list[RunResult] = []
            for rep in range(args.repeat):
                print(f"[{k}/{total}] {prob.id} {solver} run {rep + 1}/{args.repeat} ... ",
                      end="", file=sys.stderr, flush=True)
                res = run_once(solver, prob, args, args.timeouts[solver])
                runs.append(res)
                shown = f"{res.time_s:.3f} s" if res.time_s is not None else f"wall {res.wall_s:.1f} s"
                print(f"{res.status} {shown}" + (f" ({res.error})" if res.error else ""),
                      file=sys.stderr, flush=True)
                if res.status not in ("ok", "unconverged"):
                    break  # a timeout or a crash will not get better by repeating it
            all_runs.extend(runs)
            rows.append(aggregate(prob, solver, runs))
    return rows, all_runs


if __name__ == "__main__":
    sys.exit(main())
