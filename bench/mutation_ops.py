"""Mutation operators for ``bench/mutation.py``: small syntactic changes to one module's AST,
each a plausible slip (an off-by-one comparison, a swapped operator, a dropped ``not``, a
forgotten call), enumerated in a fixed order so that a mutant has a stable id.

Not mutated: docstrings, strings, annotations and type unions (``X | None``), class decorators
(``dataclass(frozen=True)``), ``assert`` statements (internal invariants) and logging calls
(what a log line says is not behaviour the suite should pin down).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass

COMPARE = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
           ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.In: ast.NotIn, ast.NotIn: ast.In,
           ast.Is: ast.IsNot, ast.IsNot: ast.Is}
BINARY = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
          ast.FloorDiv: ast.Mult, ast.Mod: ast.FloorDiv, ast.Pow: ast.Mult,
          ast.BitOr: ast.BitAnd, ast.BitAnd: ast.BitOr, ast.BitXor: ast.BitOr,
          ast.LShift: ast.RShift, ast.RShift: ast.LShift}
SYMBOL = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
          ast.NotEq: "!=", ast.In: "in", ast.NotIn: "not in", ast.Is: "is", ast.IsNot: "is not",
          ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
          ast.Mod: "%", ast.Pow: "**", ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^",
          ast.LShift: "<<", ast.RShift: ">>", ast.And: "and", ast.Or: "or"}
LOGGERS = {"log", "logger", "logging", "warnings"}


@dataclass(frozen=True)
class Mutant:
    """One change: where it is (``line``, ``col`` of the changed node) and what it does. ``id``
    is stable while the module's code around it does not move."""

    module: str
    index: int
    line: int
    col: int
    kind: str
    detail: str
    end_line: int = 0

    @property
    def id(self) -> str:
        return f"{self.module}:{self.line}:{self.col}:{self.kind}"


def _is_log_call(node: ast.AST) -> bool:
    if not isinstance(node, ast.Call):
        return False
    f = node.func
    while isinstance(f, ast.Attribute):
        if isinstance(f.value, ast.Name) and f.value.id in LOGGERS:
            return True
        f = f.value
    return isinstance(f, ast.Name) and f.id in ("print",)


TYPE_NAMES = {"int", "str", "float", "bool", "bytes", "list", "dict", "tuple", "set", "object"}


def _is_type_union(node: ast.AST) -> bool:
    """``X | None``, ``int | str``, ``tuple[...] | None``: a type, not arithmetic."""
    if not (isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr)):
        return False

    def typelike(x: ast.AST) -> bool:
        if isinstance(x, ast.Constant):
            return x.value is None
        if isinstance(x, ast.Name):
            return x.id in TYPE_NAMES or x.id[:1].isupper()
        if isinstance(x, ast.Attribute):
            return x.attr[:1].isupper()
        return isinstance(x, ast.Subscript) or _is_type_union(x)

    return typelike(node.left) or typelike(node.right)


def _skipped_children(node: ast.AST) -> set[int]:
    """Ids of sub-trees under ``node`` that are never mutated (annotations, docstrings, and
    the flags of a class's decorators, such as ``dataclass(frozen=True)``: flipping them
    changes how a class may be used, which the code never exercises)."""
    out: set[int] = set()
    if isinstance(node, ast.ClassDef):
        out.update(id(d) for d in node.decorator_list)
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        out.update(id(a.annotation) for a in (*node.args.args, *node.args.kwonlyargs,
                                              *node.args.posonlyargs) if a.annotation)
        for extra in (node.args.vararg, node.args.kwarg):
            if extra is not None and extra.annotation is not None:
                out.add(id(extra.annotation))
        if node.returns is not None:
            out.add(id(node.returns))
    if isinstance(node, ast.AnnAssign):
        out.add(id(node.annotation))
    body = getattr(node, "body", None)
    if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(
            body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        out.add(id(body[0]))
    return out


def _sites(tree: ast.AST) -> Iterator[tuple[ast.AST, str, str, ast.AST | None]]:
    """Every mutable site in a fixed order: ``(node, kind, detail, parent)``."""
    stack: list[tuple[ast.AST, ast.AST | None]] = [(tree, None)]
    while stack:
        node, parent = stack.pop()
        if isinstance(node, ast.Assert) or _is_log_call(node) or _is_type_union(node):
            continue
        if isinstance(node, ast.Expr) and _is_log_call(node.value):
            continue
        if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            continue
        skip = _skipped_children(node)
        yield from _node_sites(node, parent)
        children = [c for c in ast.iter_child_nodes(node) if id(c) not in skip]
        stack.extend((c, node) for c in reversed(children))


def _node_sites(node: ast.AST, parent: ast.AST | None) -> Iterator[tuple]:
    if isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            if type(op) in COMPARE:
                yield node, f"compare{i}", (f"{SYMBOL[type(op)]} -> "
                                           f"{SYMBOL[COMPARE[type(op)]]}"), parent
    elif isinstance(node, (ast.BinOp, ast.AugAssign)) and type(node.op) in BINARY:
        yield node, "binop", f"{SYMBOL[type(node.op)]} -> {SYMBOL[BINARY[type(node.op)]]}", parent
    elif isinstance(node, ast.BoolOp):
        other = "or" if isinstance(node.op, ast.And) else "and"
        yield node, "boolop", f"{SYMBOL[type(node.op)]} -> {other}", parent
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.USub)):
        yield node, "unary", f"drop {'not' if isinstance(node.op, ast.Not) else '-'}", parent
    elif isinstance(node, ast.Constant) and type(node.value) in (int, float, bool):
        if isinstance(node.value, bool):
            yield node, "const", f"{node.value} -> {not node.value}", parent
        else:
            yield node, "const", f"{node.value!r} -> {node.value + 1!r}", parent
    elif isinstance(node, (ast.If, ast.While, ast.IfExp)) and not isinstance(
            node.test, (ast.Compare, ast.UnaryOp, ast.BoolOp)):
        yield node, "negate", "condition -> not condition", parent
    elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        yield node, "drop-call", "call statement -> pass", parent
    elif isinstance(node, ast.Return) and node.value is not None and not (
            isinstance(node.value, ast.Constant) and node.value.value is None):
        yield node, "return-none", "return value -> return None", parent
    elif isinstance(node, ast.Break):
        yield node, "break", "break -> continue", parent
    elif isinstance(node, ast.Continue):
        yield node, "continue", "continue -> break", parent


def mutants(module: str, source: str) -> list[Mutant]:
    """Every mutant of ``source`` (the text of ``module``, a repository-relative path)."""
    tree = ast.parse(source)
    return [Mutant(module, i, getattr(node, "lineno", 0), getattr(node, "col_offset", 0), kind,
                   detail, _last_line(node)) for i, (node, kind, detail, _) in enumerate(_sites(tree))]


def _last_line(node: ast.AST) -> int:
    """The last line the change is on (a condition's, not its block's)."""
    if isinstance(node, (ast.If, ast.While)):
        node = node.test
    return getattr(node, "end_lineno", 0) or getattr(node, "lineno", 0)


class _Replace(ast.NodeTransformer):
    def __init__(self, old: ast.AST, new: ast.AST) -> None:
        self.old, self.new = old, new

    def generic_visit(self, node: ast.AST) -> ast.AST:
        for field, value in ast.iter_fields(node):
            if isinstance(value, list):
                value[:] = [self.new if v is self.old else v for v in value]
            elif value is self.old:
                setattr(node, field, self.new)
            else:
                continue
        return super().generic_visit(node)


def apply(source: str, mutant: Mutant) -> str:
    """``source`` with ``mutant`` applied (as ``ast.unparse`` writes it)."""
    tree = ast.parse(source)
    for i, (node, kind, _, _) in enumerate(_sites(tree)):
        if i == mutant.index:
            break
    else:
        raise ValueError(f"{mutant.id}: no such site")
    if kind != mutant.kind or getattr(node, "lineno", 0) != mutant.line:
        raise ValueError(f"{mutant.id}: the module changed since the mutants were listed")
    replacement = _mutated(node, kind)
    if replacement is not node:
        _Replace(node, replacement).visit(tree)
    return ast.unparse(ast.fix_missing_locations(tree))


def _mutated(node: ast.AST, kind: str) -> ast.AST:
    if kind.startswith("compare"):
        i = int(kind[len("compare"):])
        node.ops[i] = COMPARE[type(node.ops[i])]()
        return node
    if kind == "binop":
        node.op = BINARY[type(node.op)]()
        return node
    if kind == "boolop":
        node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        return node
    if kind == "unary":
        return node.operand
    if kind == "const":
        node.value = (not node.value) if isinstance(node.value, bool) else node.value + 1
        return node
    if kind == "negate":
        node.test = ast.UnaryOp(ast.Not(), node.test)
        return node
    if kind == "drop-call":
        return ast.Pass()
    if kind == "return-none":
        node.value = ast.Constant(None)
        return node
    if kind == "break":
        return ast.Continue()
    if kind == "continue":
        return ast.Break()
    raise ValueError(kind)
