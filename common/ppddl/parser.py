"""Parse PPDDL domain and problem files into the lifted model, checking them as we go.

Every error names the file, line and column of the offending expression (``PPDDLError``). A file
may hold a domain, a problem, or both (several IPPC files do).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterable

import logging

from common.ppddl import model as m
from common.ppddl.errors import PPDDLError, SourceLocation
from common.ppddl.sexpr import SExpr, SList, Symbol, read_sexprs

log = logging.getLogger(__name__)

SUPPORTED_REQUIREMENTS = frozenset(
    {
        ":strips", ":typing", ":equality", ":negative-preconditions", ":disjunctive-preconditions",
        ":existential-preconditions", ":universal-preconditions", ":quantified-preconditions",
        ":conditional-effects", ":probabilistic-effects", ":rewards", ":adl", ":action-costs",
        ":mdp",
    }
)
NUMERIC_FUNCTIONS = frozenset({"total-cost", "reward"})


@dataclass(frozen=True)
class ParsedFiles:
    """The domain and problem found in one or two files."""

    domain: m.Domain
    problem: m.Problem


def load(paths: Iterable[str | Path]) -> ParsedFiles:
    """Parse the given files and return their one domain and one problem.

    Files may be given in any order; each may contain a domain, a problem or both.
    """
    sources = []
    for raw in paths:
        path = str(raw)
        try:
            text = Path(path).read_text(encoding="utf-8", errors="surrogateescape")
        except OSError as exc:
            raise PPDDLError(f"cannot read file: {exc.strerror or exc}", SourceLocation(path, 1, 1)) from exc
        sources.append((text, path))
    return load_texts(sources)


def load_texts(sources: Iterable[tuple[str, str]]) -> ParsedFiles:
    """:func:`load` for PPDDL held in memory: ``(text, name)`` pairs, ``name`` standing for the
    file in error messages (a domain package's generated model, say)."""
    domains: list[tuple[SList, str]] = []
    problems: list[tuple[SList, str]] = []
    first_path = ""
    for text, path in sources:
        first_path = first_path or path
        for expr in read_sexprs(text, path):
            kind = _define_kind(expr)
            (domains if kind == "domain" else problems).append((expr, path))
    if not domains:
        raise PPDDLError("no (define (domain ...)) found in the given files", SourceLocation(first_path, 1, 1))
    if not problems:
        raise PPDDLError("no (define (problem ...)) found in the given files", SourceLocation(first_path, 1, 1))
    if len(problems) > 1:
        raise PPDDLError("more than one problem given; pass one", problems[1][0].location)
    problem_expr, problem_path = problems[0]
    wanted = _problem_domain_name(problem_expr)
    matching = [d for d in domains if _define_name(d[0]) == wanted]
    # A domain given in a file of its own wins over a copy embedded in the problem file (the
    # ippc2008 ex-blocksworld problems embed an older copy); to use the embedded one, pass the
    # problem file alone (as the ippc2006 pitchcatch problems need).
    matching.sort(key=lambda d: d[1] == problem_path)
    if len(matching) > 1:
        log.info("%s: using domain '%s' from %s, not the copy in %s", problem_expr.location, wanted,
                 matching[0][1], problem_path)
    if not matching:
        names = ", ".join(sorted(_define_name(d[0]) for d in domains))
        raise PPDDLError(f"problem is for domain '{wanted}', but the files define only: {names}", problem_expr.location)
    domain = parse_domain(matching[0][0])
    return ParsedFiles(domain, parse_problem(problem_expr, domain))


# ----------------------------------------------------------------------------- helpers
def _expect_list(expr: SExpr, what: str) -> SList:
    if not isinstance(expr, SList):
        raise PPDDLError(f"expected {what} in parentheses, found '{expr}'", expr.location)
    return expr


def _expect_symbol(expr: SExpr, what: str) -> Symbol:
    if not isinstance(expr, Symbol):
        raise PPDDLError(f"expected {what}, found a list", expr.location)
    return expr


def _define_kind(expr: SExpr) -> str:
    lst = _expect_list(expr, "(define ...)")
    if lst.head() != "define" or len(lst) < 2:
        raise PPDDLError("expected (define (domain NAME) ...) or (define (problem NAME) ...)", lst.location)
    header = _expect_list(lst[1], "(domain NAME) or (problem NAME)")
    if header.head() not in ("domain", "problem") or len(header) != 2:
        raise PPDDLError("expected (domain NAME) or (problem NAME)", header.location)
    return header.head()  # type: ignore[return-value]


def _define_name(expr: SList) -> str:
    return _expect_symbol(expr[1][1], "a name").text


def _problem_domain_name(expr: SList) -> str:
    for section in expr.items[2:]:
        if isinstance(section, SList) and section.head() == ":domain" and len(section) == 2:
            return _expect_symbol(section[1], "a domain name").text
    raise PPDDLError("problem has no (:domain NAME) section", expr.location)


def _parse_number(sym: SExpr, what: str) -> Fraction:
    sym = _expect_symbol(sym, what)
    try:
        return Fraction(sym.text)
    except (ValueError, ZeroDivisionError):
        raise PPDDLError(f"expected {what}, found '{sym.text}'", sym.location) from None


def _parse_typed_list(items: Iterable[SExpr], *, variables: bool, what: str) -> list[tuple[m.TypedName, SourceLocation, SourceLocation | None]]:
    """``a b - t c - u`` → typed names, each with its location and its type's location."""
    result: list[tuple[m.TypedName, SourceLocation, SourceLocation | None]] = []
    pending: list[Symbol] = []
    items = list(items)
    i = 0
    while i < len(items):
        item = items[i]
        if isinstance(item, SList):
            if item.head() == "either":
                raise PPDDLError("'either' types are not supported", item.location)
            raise PPDDLError(f"expected a {what}, found a list", item.location)
        if item.text.startswith("-") and len(item.text) > 1:
            # "?loc -zone": a type glued to its dash, as in published IPPC files.
            item, type_sym = Symbol("-", item.location), Symbol(item.text[1:], item.location)
            items[i + 1:i + 1] = [type_sym]
        if item.text == "-":
            if i + 1 >= len(items):
                raise PPDDLError("'-' must be followed by a type", item.location)
            type_expr = items[i + 1]
            if isinstance(type_expr, SList):
                raise PPDDLError("'either' types are not supported" if type_expr.head() == "either"
                                 else "expected a type name after '-'", type_expr.location)
            if not pending:
                raise PPDDLError(f"type '{type_expr.text}' given to no {what}", item.location)
            for name in pending:
                result.append((m.TypedName(name.text, type_expr.text), name.location, type_expr.location))
            pending = []
            i += 2
            continue
        if variables != item.text.startswith("?"):
            kind = "variable (?name)" if variables else "name (not a ?variable)"
            raise PPDDLError(f"expected a {kind}, found '{item.text}'", item.location)
        pending.append(item)
        i += 1
    for name in pending:
        result.append((m.TypedName(name.text), name.location, None))
    return result


# ----------------------------------------------------------------------------- domain
def parse_domain(expr: SList) -> m.Domain:
    """Parse and check a ``(define (domain ...))`` expression."""
    path = expr.location.path
    name = _define_name(expr)
    requirements: set[str] = {":strips"}
    types: dict[str, str | None] = {m.OBJECT_TYPE: None}
    constants: list[m.TypedName] = []
    predicates: dict[str, m.Predicate] = {}
    functions: set[str] = set()
    action_exprs: list[SList] = []
    type_uses: list[tuple[str, SourceLocation]] = []
    constant_exprs: list[tuple[m.TypedName, SourceLocation, SourceLocation | None]] = []

    for section in expr.items[2:]:
        if isinstance(section, Symbol):
            # A stray token between sections (ippc2006/elevators/p07 has ")07"): say so, go on.
            log.warning("%s: ignoring stray '%s' between domain sections", section.location, section.text)
            continue
        key = section.head()
        body = section.items[1:]
        if key == ":requirements":
            for req in body:
                req = _expect_symbol(req, "a requirement")
                if req.text not in SUPPORTED_REQUIREMENTS:
                    raise PPDDLError(f"unsupported requirement '{req.text}'", req.location)
                requirements.add(req.text)
        elif key == ":types":
            for typed, loc, type_loc in _parse_typed_list(body, variables=False, what="type"):
                if typed.name == m.OBJECT_TYPE:
                    continue
                if typed.name in types and types[typed.name] not in (None, m.OBJECT_TYPE, typed.type):
                    raise PPDDLError(f"type '{typed.name}' declared twice with different parents", loc)
                types[typed.name] = typed.type
                if typed.type not in types:
                    types[typed.type] = m.OBJECT_TYPE  # a parent named only as a parent is a type too
        elif key == ":constants":
            constant_exprs.extend(_parse_typed_list(body, variables=False, what="constant"))
        elif key == ":predicates":
            for pred_expr in body:
                pred_expr = _expect_list(pred_expr, "a predicate declaration")
                pname = _expect_symbol(pred_expr[0], "a predicate name") if len(pred_expr) else None
                if pname is None:
                    raise PPDDLError("empty predicate declaration", pred_expr.location)
                if pname.text in predicates:
                    raise PPDDLError(f"predicate '{pname.text}' declared twice", pname.location)
                params = _parse_typed_list(pred_expr.items[1:], variables=True, what="parameter")
                type_uses.extend((t.type, tloc) for t, _, tloc in params if tloc is not None)
                predicates[pname.text] = m.Predicate(pname.text, tuple(t for t, _, _ in params))
        elif key == ":functions":
            for fn_expr in body:
                if isinstance(fn_expr, Symbol) and fn_expr.text in ("-", "number"):
                    continue
                fn_expr = _expect_list(fn_expr, "a function declaration")
                fname = _expect_symbol(fn_expr[0], "a function name")
                if fname.text not in NUMERIC_FUNCTIONS or len(fn_expr) != 1:
                    raise PPDDLError(f"unsupported numeric function '{fname.text}' (only (total-cost) and (reward))", fname.location)
                functions.add(fname.text)
        elif key == ":action":
            action_exprs.append(section)
        elif key in (":derived", ":axiom"):
            raise PPDDLError(f"unsupported section '{key}' (derived predicates)", section.location)
        else:
            raise PPDDLError(f"unknown domain section '{key}'", section.location)

    for type_name, loc in type_uses:
        _check_type(type_name, types, loc)
    for typed, loc, type_loc in constant_exprs:
        if type_loc is not None:
            _check_type(typed.type, types, type_loc)
        constants.append(typed)
    if ":rewards" in requirements:
        functions.add("reward")
    if ":action-costs" in requirements:
        functions.add("total-cost")
    domain = m.Domain(name, frozenset(requirements), types, tuple(constants), predicates, frozenset(functions), (), path)
    constant_types = {c.name: c.type for c in constants}
    actions = []
    seen: set[str] = set()
    for action_expr in action_exprs:
        action = _parse_action(action_expr, domain, constant_types)
        if action.name in seen:
            raise PPDDLError(f"action '{action.name}' defined twice", action_expr.location)
        seen.add(action.name)
        actions.append(action)
    return m.Domain(name, frozenset(requirements), types, tuple(constants), predicates, frozenset(functions), tuple(actions), path)


def _check_type(type_name: str, types: dict[str, str | None], loc: SourceLocation) -> None:
    if type_name not in types:
        raise PPDDLError(f"undefined type '{type_name}'", loc)


class _Scope:
    """What names a formula or effect may use: variables in scope and the known objects."""

    def __init__(self, domain: m.Domain, objects: dict[str, str], variables: dict[str, str]) -> None:
        self.domain = domain
        self.objects = objects
        self.variables = variables

    def bind(self, typed: list[tuple[m.TypedName, SourceLocation, SourceLocation | None]]) -> "_Scope":
        variables = dict(self.variables)
        for t, _, type_loc in typed:
            if type_loc is not None:
                _check_type(t.type, self.domain.types, type_loc)
            variables[t.name] = t.type
        return _Scope(self.domain, self.objects, variables)

    def term(self, expr: SExpr) -> str:
        sym = _expect_symbol(expr, "a term (variable or object)")
        if sym.text.startswith("?"):
            if sym.text not in self.variables:
                raise PPDDLError(f"undefined variable '{sym.text}'", sym.location)
        elif sym.text not in self.objects:
            raise PPDDLError(f"undefined object or constant '{sym.text}'", sym.location)
        return sym.text

    def term_type(self, term: str) -> str:
        return self.variables[term] if term.startswith("?") else self.objects[term]


def _parse_action(expr: SList, domain: m.Domain, constants: dict[str, str]) -> m.Action:
    if len(expr) < 2:
        raise PPDDLError("action without a name", expr.location)
    name = _expect_symbol(expr[1], "an action name").text
    parameters: list[tuple[m.TypedName, SourceLocation, SourceLocation | None]] = []
    precondition: m.Formula = m.TRUE
    effect: m.Effect = m.NO_EFFECT
    items = expr.items[2:]
    if len(items) % 2:
        raise PPDDLError(f"action '{name}': expected ':keyword value' pairs", items[-1].location)
    scope = _Scope(domain, constants, {})
    pending: dict[str, SExpr] = {}
    for key_expr, value in zip(items[::2], items[1::2]):
        key = _expect_symbol(key_expr, "an action keyword").text
        if key not in (":parameters", ":precondition", ":effect"):
            raise PPDDLError(f"unknown action keyword '{key}'", key_expr.location)
        pending[key] = value
    if ":parameters" in pending:
        params_expr = _expect_list(pending[":parameters"], "a parameter list")
        parameters = _parse_typed_list(params_expr.items, variables=True, what="parameter")
        names = [t.name for t, _, _ in parameters]
        for (t, loc, _), count in zip(parameters, (names.count(n) for n in names)):
            if count > 1:
                raise PPDDLError(f"parameter '{t.name}' declared twice", loc)
        scope = scope.bind(parameters)
    if ":precondition" in pending:
        precondition = parse_formula(pending[":precondition"], scope)
    if ":effect" in pending:
        effect = _parse_effect(pending[":effect"], scope)
    return m.Action(name, tuple(t for t, _, _ in parameters), precondition, effect, expr.location)


# ----------------------------------------------------------------------------- formulas
def _bare_atom(expr: SExpr, scope: _Scope) -> m.Atom | None:
    """A 0-ary predicate written without parentheses (``dead``), as some IPPC files do."""
    if isinstance(expr, Symbol):
        predicate = scope.domain.predicates.get(expr.text)
        if predicate is not None and predicate.arity == 0:
            return m.Atom(expr.text, (), expr.location)
    return None


def parse_formula(expr: SExpr, scope: _Scope) -> m.Formula:
    """Parse a goal description (precondition, condition or goal)."""
    bare = _bare_atom(expr, scope)
    if bare is not None:
        return bare
    lst = _expect_list(expr, "a formula")
    key = lst.head()
    if not lst.items:
        return m.TRUE
    if key == "and":
        return m.And(tuple(parse_formula(e, scope) for e in lst.items[1:]))
    if key == "or":
        return m.Or(tuple(parse_formula(e, scope) for e in lst.items[1:]))
    if key == "not":
        _arity(lst, 1, "not")
        return m.Not(parse_formula(lst[1], scope))
    if key == "imply":
        _arity(lst, 2, "imply")
        return m.Imply(parse_formula(lst[1], scope), parse_formula(lst[2], scope))
    if key in ("exists", "forall"):
        _arity(lst, 2, key)
        typed = _parse_typed_list(_expect_list(lst[1], "a variable list").items, variables=True, what="variable")
        inner = scope.bind(typed)
        body = parse_formula(lst[2], inner)
        variables = tuple(t for t, _, _ in typed)
        return m.Exists(variables, body) if key == "exists" else m.Forall(variables, body)
    if key == "=":
        _arity(lst, 2, "=")
        return m.Equals(scope.term(lst[1]), scope.term(lst[2]))
    return _parse_atom(lst, scope)


def _arity(lst: SList, n: int, what: str) -> None:
    if len(lst) != n + 1:
        raise PPDDLError(f"'{what}' takes {n} argument{'s' if n > 1 else ''}, found {len(lst) - 1}", lst.location)


def _parse_atom(lst: SList, scope: _Scope) -> m.Atom:
    head = lst[0]
    if isinstance(head, SList):
        raise PPDDLError("expected a predicate name, found a list", head.location)
    predicate = scope.domain.predicates.get(head.text)
    if predicate is None:
        raise PPDDLError(f"undefined predicate '{head.text}'", head.location)
    if len(lst) - 1 != predicate.arity:
        raise PPDDLError(
            f"predicate '{head.text}' takes {predicate.arity} argument{'s' if predicate.arity != 1 else ''}, "
            f"found {len(lst) - 1}", lst.location)
    args = []
    for arg_expr, param in zip(lst.items[1:], predicate.parameters):
        term = scope.term(arg_expr)
        if not term.startswith("?"):
            actual = scope.term_type(term)
            if not scope.domain.is_subtype(actual, param.type):
                raise PPDDLError(
                    f"'{term}' is of type '{actual}', but predicate '{head.text}' expects '{param.type}' here",
                    arg_expr.location)
        args.append(term)
    return m.Atom(head.text, tuple(args), lst.location)


# ----------------------------------------------------------------------------- effects
def _parse_effect(expr: SExpr, scope: _Scope) -> m.Effect:
    bare = _bare_atom(expr, scope)
    if bare is not None:
        return m.AddEffect(bare)
    lst = _expect_list(expr, "an effect")
    if not lst.items:
        return m.NO_EFFECT
    key = lst.head()
    if key == "and":
        return m.AndEffect(tuple(_parse_effect(e, scope) for e in lst.items[1:]))
    if key == "not":
        _arity(lst, 1, "not")
        inner = _expect_list(lst[1], "an atom")
        if inner.head() in ("and", "or", "not", "when", "forall", "exists", "probabilistic"):
            raise PPDDLError("'not' in an effect must wrap an atom", inner.location)
        return m.DeleteEffect(_parse_atom(inner, scope))
    if key == "when":
        _arity(lst, 2, "when")
        return m.WhenEffect(parse_formula(lst[1], scope), _parse_effect(lst[2], scope))
    if key == "forall":
        _arity(lst, 2, "forall")
        typed = _parse_typed_list(_expect_list(lst[1], "a variable list").items, variables=True, what="variable")
        return m.ForallEffect(tuple(t for t, _, _ in typed), _parse_effect(lst[2], scope.bind(typed)))
    if key == "probabilistic":
        return _parse_probabilistic(lst, scope)
    if key in ("increase", "decrease"):
        return _parse_numeric_effect(lst, scope, key)
    if key in ("assign", "scale-up", "scale-down"):
        raise PPDDLError(f"unsupported numeric effect '{key}'", lst.location)
    if key == "or" or key == "exists" or key == "imply":
        raise PPDDLError(f"'{key}' is not allowed in an effect", lst.location)
    return m.AddEffect(_parse_atom(lst, scope))


def _parse_probabilistic(lst: SList, scope: _Scope) -> m.ProbabilisticEffect:
    items = lst.items[1:]
    if len(items) % 2:
        raise PPDDLError("'probabilistic' takes pairs of probability and effect", lst.location)
    branches = []
    total = Fraction(0)
    for prob_expr, eff_expr in zip(items[::2], items[1::2]):
        prob = _parse_number(prob_expr, "a probability")
        if not 0 <= prob <= 1:
            raise PPDDLError(f"probability {prob_expr} is not between 0 and 1", prob_expr.location)
        total += prob
        branches.append((prob, _parse_effect(eff_expr, scope)))
    if total > 1:
        raise PPDDLError(f"probabilities sum to {float(total):g} (exactly {total}), more than 1", lst.location)
    return m.ProbabilisticEffect(tuple(branches))


def _parse_numeric_effect(lst: SList, scope: _Scope, key: str) -> m.NumericEffect:
    """``(increase (total-cost) 3)``, ``(decrease (reward) 1)``; IPPC files also write ``reward`` bare."""
    _arity(lst, 2, key)
    fn = lst[1]
    if isinstance(fn, SList):
        fname = _expect_symbol(fn[0], "a function name").text if len(fn) == 1 else ""
    else:
        fname = fn.text
    if fname not in NUMERIC_FUNCTIONS:
        raise PPDDLError(f"unsupported numeric function in '{key}' (only (total-cost) and (reward))", fn.location)
    if isinstance(lst[2], SList):
        raise PPDDLError(f"only constant amounts are supported in '{key}'", lst[2].location)
    amount = _parse_number(lst[2], "a number")
    signed = amount if key == "increase" else -amount
    if fname == "total-cost" and signed < 0:
        raise PPDDLError("action costs must not be negative", lst[2].location)
    return m.NumericEffect(fname, signed)


# ----------------------------------------------------------------------------- problem
def parse_problem(expr: SList, domain: m.Domain) -> m.Problem:
    """Parse and check a ``(define (problem ...))`` expression against its domain."""
    path = expr.location.path
    name = _define_name(expr)
    objects: list[m.TypedName] = list(domain.constants)
    object_types = {c.name: c.type for c in domain.constants}
    init_exprs: list[SExpr] = []
    goal_expr: SExpr | None = None
    goal_reward: Fraction | None = None
    metric: tuple[str, str] | None = None
    domain_name = ""
    for section in expr.items[2:]:
        section = _expect_list(section, "a problem section")
        key = section.head()
        body = section.items[1:]
        if key == ":domain":
            domain_name = _expect_symbol(body[0], "a domain name").text if body else ""
        elif key == ":requirements":
            for req in body:
                req = _expect_symbol(req, "a requirement")
                if req.text not in SUPPORTED_REQUIREMENTS:
                    raise PPDDLError(f"unsupported requirement '{req.text}'", req.location)
        elif key == ":objects":
            for typed, loc, type_loc in _parse_typed_list(body, variables=False, what="object"):
                if type_loc is not None:
                    _check_type(typed.type, domain.types, type_loc)
                if typed.name in object_types and object_types[typed.name] != typed.type:
                    raise PPDDLError(f"object '{typed.name}' declared twice with different types", loc)
                if typed.name not in object_types:
                    objects.append(typed)
                object_types[typed.name] = typed.type
        elif key == ":init":
            init_exprs.extend(body)
        elif key == ":goal":
            if len(body) != 1:
                raise PPDDLError("(:goal ...) takes one formula", section.location)
            goal_expr = body[0]
        elif key == ":goal-reward":
            if len(body) != 1:
                raise PPDDLError("(:goal-reward N) takes one number", section.location)
            goal_reward = _parse_number(body[0], "a number")
        elif key == ":metric":
            if len(body) != 2:
                raise PPDDLError("expected (:metric maximize|minimize (FUNCTION))", section.location)
            direction = _expect_symbol(body[0], "maximize or minimize")
            if direction.text not in ("maximize", "minimize"):
                raise PPDDLError(f"expected maximize or minimize, found '{direction.text}'", direction.location)
            fn = _expect_list(body[1], "a function term")
            fname = _expect_symbol(fn[0], "a function name").text if len(fn) else ""
            if fname not in NUMERIC_FUNCTIONS:
                raise PPDDLError(f"unsupported metric '({fname})'", fn.location)
            metric = (direction.text, fname)
        elif key == ":horizon":
            raise PPDDLError("(:horizon ...) in a problem is not supported; pass --horizon", section.location)
        else:
            raise PPDDLError(f"unknown problem section '{key}'", section.location)
    if domain_name != domain.name:
        raise PPDDLError(f"problem is for domain '{domain_name}', not '{domain.name}'", expr.location)
    scope = _Scope(domain, object_types, {})
    init: list[m.Atom] = []
    for item in init_exprs:
        item = _expect_list(item, "an initial atom")
        if item.head() == "=":
            _parse_numeric_init(item)
            continue
        if item.head() == "not":
            continue  # closed world: a negative initial literal says nothing new
        init.append(_parse_atom(item, scope))
    if goal_expr is None:
        raise PPDDLError("problem has no (:goal ...)", expr.location)
    goal = parse_formula(goal_expr, scope)
    return m.Problem(name, domain_name, tuple(objects), tuple(dict.fromkeys(init)), goal, goal_reward, metric, path)


def _parse_numeric_init(item: SList) -> None:
    _arity(item, 2, "=")
    fn = _expect_list(item[1], "a function term")
    fname = _expect_symbol(fn[0], "a function name").text if len(fn) else ""
    if fname not in NUMERIC_FUNCTIONS:
        raise PPDDLError(f"unsupported numeric function '{fname}' (only (total-cost) and (reward))", fn.location)
    _parse_number(item[2], "a number")
