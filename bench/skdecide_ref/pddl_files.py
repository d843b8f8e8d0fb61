"""Split PPDDL files into one domain file and one problem file for plado.

Why: plado's parser (used by scikit-decide's ``PladoPPddlDomain``) reads exactly one
``(define (domain ...))`` from the domain path and exactly one ``(define (problem ...))``
from the problem path. Several IPPC problem files (e.g. ippc2008/triangle-tireworld) also
embed their domain before the problem, which plado rejects with
``UnexpectedToken ... Expected problem``. This module finds the top-level ``define`` forms
in both files and writes a clean pair of files to a working directory.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class DefineForm:
    """One top-level ``(define (KIND NAME) ...)`` form of a PDDL file."""

    kind: str  # "domain" or "problem"
    name: str
    text: str  # the form itself, comments removed
    domain_of_problem: str | None = None  # the ``(:domain X)`` of a problem


def _strip_comments(text: str) -> str:
    """Remove ``;`` comments (PDDL has no string literals, so this is safe)."""
    return "\n".join(line.split(";", 1)[0] for line in text.splitlines())


def define_forms(text: str) -> list[DefineForm]:
    """Return the top-level ``define`` forms of a PDDL text, in file order."""
    clean = _strip_comments(text)
    forms: list[DefineForm] = []
    depth = 0
    start = -1
    for i, ch in enumerate(clean):
        if ch == "(":
            if depth == 0:
                start = i
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth == 0 and start >= 0:
                forms.append(_classify(clean[start : i + 1]))
                start = -1
            if depth < 0:
                raise ValueError("unbalanced parentheses in PDDL text")
    if depth != 0:
        raise ValueError("unbalanced parentheses in PDDL text")
    return [f for f in forms if f.kind in ("domain", "problem")]


_HEAD = re.compile(r"^\(\s*define\s*\(\s*(domain|problem)\s+([^\s()]+)\s*\)", re.I)
_DOMAIN_REF = re.compile(r"\(\s*:domain\s+([^\s()]+)\s*\)", re.I)


def _classify(form: str) -> DefineForm:
    m = _HEAD.match(form)
    if not m:
        return DefineForm(kind="other", name="", text=form)
    kind, name = m.group(1).lower(), m.group(2).lower()
    dom = None
    if kind == "problem":
        r = _DOMAIN_REF.search(form)
        dom = r.group(1).lower() if r else None
    return DefineForm(kind=kind, name=name, text=form, domain_of_problem=dom)


def split_for_plado(
    domain_path: str | Path,
    problem_path: str | Path,
    workdir: str | Path,
    problem_name: str | None = None,
) -> tuple[Path, Path]:
    """Write ``domain.pddl`` and ``problem.pddl`` under ``workdir`` for plado.

    The problem is the (first, or the one named ``problem_name``) problem form found in
    ``problem_path``. Its domain is the form named by its ``(:domain X)``, looked up first
    in ``domain_path`` and then in ``problem_path`` (the domain file is the one both
    solvers are given, so it wins when both define the same name).
    """
    dom_forms = define_forms(Path(domain_path).read_text())
    prob_forms = define_forms(Path(problem_path).read_text())
    problems = [f for f in prob_forms if f.kind == "problem"]
    if problem_name is not None:
        problems = [f for f in problems if f.name == problem_name.lower()]
    if not problems:
        raise ValueError(f"no problem definition in {problem_path}")
    problem = problems[0]
    candidates = [f for f in dom_forms + prob_forms if f.kind == "domain"]
    matching = [f for f in candidates if f.name == problem.domain_of_problem]
    if matching:
        domain = matching[0]
    elif candidates:
        domain = candidates[0]
    else:
        raise ValueError(f"no domain definition in {domain_path} or {problem_path}")
    out = Path(workdir)
    out.mkdir(parents=True, exist_ok=True)
    dom_file, prob_file = out / "domain.pddl", out / "problem.pddl"
    dom_file.write_text(domain.text + "\n")
    prob_file.write_text(problem.text + "\n")
    return dom_file, prob_file
