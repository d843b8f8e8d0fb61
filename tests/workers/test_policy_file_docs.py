"""The examples of ``docs/policy-format.md`` are the format, as the real reader and writer
(``common/policy_file.py``) have it.

- The Python example runs as written, and the file it writes is read back by ``read_policy``.
- Every JSON example (the fenced blocks that start with ``{`` or ``"``) is put in its place in a
  real file, its ``...`` holes filled from that file, and the whole is read by
  ``policy_from_plain``: a missing or misspelt required field, or a value of the wrong type,
  is a ``PolicyFormatError``. Every field an example names must also be one the writer writes
  there, so a misspelt optional field (which the reader would skip) fails too.
- The same check on copies of the doc with one field name or type broken fails.

The doc's notation: ``...`` (or ``{...}``, ``[...]``, ``"..."``, ``[...7 joints...]``) leaves a
value out; a trailing ``, ...`` means more members like those shown; ``a | b`` is either; a bare
word (``pose``, ``grasp pose``) names a value of that kind.
"""

from __future__ import annotations

import copy
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest

from common.policy_file import (
    FORMAT,
    PolicyFormatError,
    policy_from_plain,
    policy_to_plain,
    read_policy,
)
from common.scene import Resource

DOC = Path(__file__).resolve().parents[2] / "docs" / "policy-format.md"

# -- the Python example -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def example_file(tmp_path_factory) -> Path:
    """The policy file the doc's Python example writes (the example validates it itself)."""
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.DOTALL)
    assert len(blocks) == 1
    folder = tmp_path_factory.mktemp("docs_example")
    here = os.getcwd()
    os.chdir(folder)
    try:
        exec(compile(blocks[0], str(DOC), "exec"), {"__name__": "docs_example"})  # noqa: S102
    finally:
        os.chdir(here)
    return folder / "policy.json"


def test_the_documented_example_runs_and_its_file_reads_back(example_file):
    policy = read_policy(example_file)
    assert policy.format == FORMAT
    # The example's path: pick (ok or crushed), then place; the crushed child stays open.
    assert [(n.id, n.leaf, n.edge and n.edge.action.schema) for n in policy.nodes] == [
        (0, None, "pick"), (1, None, "place"), (2, "open", None), (3, "goal", None)]


# -- the JSON examples: the doc's notation ----------------------------------------------------


@dataclass(frozen=True)
class Hole:
    """A value the example leaves out (``...``, ``"..."``, ``[...]``, ``{...}``, ``pose``)."""


@dataclass(frozen=True)
class Choice:
    """``a | b``: either alternative."""

    options: tuple[Any, ...]


@dataclass(frozen=True)
class DocObject:
    """An object of an example; ``more``: a trailing ``...`` (other fields not shown)."""

    members: dict[str, Any]
    more: bool


@dataclass(frozen=True)
class DocList:
    """A list of an example; ``more``: a trailing ``...`` (more items like these)."""

    items: list[Any]
    more: bool


class DocMismatch(AssertionError):
    """An example that does not match what the writer writes."""


_TOKEN = re.compile(r"""\s*(?:(?P<string>"(?:[^"\\]|\\.)*")
                      |(?P<number>-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)
                      |(?P<ellipsis>\.\.\.)
                      |(?P<punct>[{}\[\]:,|])
                      |(?P<word>[A-Za-z_](?:[A-Za-z_ ]*[A-Za-z_])?))""", re.VERBOSE)


def _tokens(text: str) -> list[tuple[str, str]]:
    text = re.sub(r"\.\.\.[^.\[\]{}\n]+\.\.\.", "...", text)  # [...7 joints...]: a hole
    out, i = [], 0
    while text[i:].strip():
        m = _TOKEN.match(text, i)
        if m is None:
            raise DocMismatch(f"cannot read the example at {text[i:i + 30]!r}")
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
        i = m.end()
    return out


class _Parser:
    def __init__(self, text: str) -> None:
        self.tokens = _tokens(text)
        self.i = 0

    def peek(self) -> str | None:
        return self.tokens[self.i][1] if self.i < len(self.tokens) else None

    def take(self, expected: str | None = None) -> tuple[str, str]:
        kind, value = self.tokens[self.i]
        if expected is not None and value != expected:
            raise DocMismatch(f"expected {expected!r}, found {value!r}")
        self.i += 1
        return kind, value

    def value(self) -> Any:
        options = [self.single()]
        while self.peek() == "|":
            self.take("|")
            options.append(self.single())
        return options[0] if len(options) == 1 else Choice(tuple(options))

    def single(self) -> Any:
        kind, token = self.take()
        if token in ("{", "["):
            return self.container(token)
        if kind == "string":
            return Hole() if token == '"..."' else token[1:-1]
        if kind == "number":
            return float(token) if any(c in token for c in ".eE") else int(token)
        if kind == "word" and token in ("true", "false", "null"):
            return {"true": True, "false": False, "null": None}[token]
        if kind in ("word", "ellipsis"):
            return Hole()
        raise DocMismatch(f"unexpected {token!r}")

    def container(self, opening: str) -> Any:
        closing = "}" if opening == "{" else "]"
        members: dict[str, Any] = {}
        items: list[Any] = []
        more = False
        while self.peek() != closing:
            if self.peek() == "...":
                self.take()
                more = True
            elif opening == "{":
                kind, key = self.take()
                if kind != "string":
                    raise DocMismatch(f"an object key must be a string, not {key}")
                self.take(":")
                members[key[1:-1]] = self.value()
            else:
                items.append(self.value())
            if self.peek() == ",":
                self.take(",")
        self.take(closing)
        if more and not (members or items):
            return Hole()  # {...} or [...]: any object or list
        return DocObject(members, more) if opening == "{" else DocList(items, more)

    def fragment(self) -> tuple[str | None, Any]:
        """An example: a value, or a member (``"goal": {...}``) as ``(name, value)``."""
        if self.tokens[0][0] == "string" and len(self.tokens) > 1 and self.tokens[1][1] == ":":
            name = self.take()[1][1:-1]
            self.take(":")
        else:
            name = None
        value = self.value()
        if self.i != len(self.tokens):
            raise DocMismatch(f"text after the example: {self.tokens[self.i][1]!r}")
        return name, value


def json_examples(text: str) -> list[str]:
    """The doc's JSON examples: fenced blocks without a language that start with ``{`` or
    ``"`` (not the error messages, not the Python example)."""
    blocks = re.findall(r"^```\n(.*?)^```", text, flags=re.DOTALL | re.MULTILINE)
    return [b for b in blocks if b.lstrip()[:1] in ('{', '"')]


# -- the JSON examples: checked against a real file -------------------------------------------

_MISSING = object()


def _matches(option: Any, real: Any) -> bool:
    if option is None or real is None:
        return option is None and real is None
    if isinstance(option, Hole):
        return True
    if isinstance(option, DocList):
        return isinstance(real, list)
    if isinstance(option, DocObject):
        return isinstance(real, dict)
    return type(option) is type(real)


def fill(doc: Any, real: Any, where: str) -> Any:
    """The example ``doc`` as plain JSON, its holes taken from ``real`` (what the writer wrote at
    that place). ``DocMismatch`` where the example names a field the writer does not write, or
    shows a container where the file has none."""
    if isinstance(doc, Hole):
        if real is _MISSING:
            raise DocMismatch(f"{where}: a value left out that the file does not have either")
        return copy.deepcopy(real)
    if isinstance(doc, Choice):
        for option in doc.options:
            if _matches(option, real):
                return fill(option, real, where)
        raise DocMismatch(f"{where}: no alternative of the example fits {real!r}")
    if isinstance(doc, DocObject):
        if not isinstance(real, dict):
            raise DocMismatch(f"{where}: an object in the example, {real!r} in the file")
        unknown = sorted(set(doc.members) - set(real))
        if unknown:
            raise DocMismatch(f"{where}: the writer writes no field {unknown} here (it writes "
                              f"{sorted(real)})")
        out = {k: fill(v, real[k], f"{where}.{k}") for k, v in doc.members.items()}
        if doc.more:
            out.update({k: copy.deepcopy(v) for k, v in real.items() if k not in out})
        return out
    if isinstance(doc, DocList):
        if real is not _MISSING and not isinstance(real, list):
            raise DocMismatch(f"{where}: a list in the example, {real!r} in the file")
        real = [] if real is _MISSING else real
        # "These, then more like them": the items shown are an instance (none more is one too;
        # the file's other items could repeat a name the example uses).
        return [fill(v, real[i] if i < len(real) else _MISSING, f"{where}[{i}]")
                for i, v in enumerate(doc.items)]
    return doc  # a value the example gives as it is: the reader judges it


def _place(name: str | None, doc: Any, base: dict) -> tuple[Any, ...]:
    """Where an example goes in a policy file, as a path of keys and indices."""
    root = next(i for i, n in enumerate(base["nodes"]) if n["id"] == base["root"])
    if name is not None:
        places = {"goal": ("goal",), "edge": ("nodes", root, "edge")}
        if name in places:
            return places[name]
    elif isinstance(doc, DocObject):
        keys = set(doc.members)
        if "format" in keys:
            return ()
        if {"id", "edge"} <= keys:
            return ("nodes", root)
        if {"v", "joints"} <= keys:
            return ("nodes", root, "state")
        if {"flag", "capacity"} <= keys:
            return ("scene", "resources", 0)
    raise DocMismatch(f"an example the test does not know the place of: {name or doc!r}")


def check_example(text: str, base: dict, source: str) -> None:
    """Put the example ``text`` in its place in ``base`` (holes filled from it) and read the
    result with the real reader. Raises ``DocMismatch`` or ``PolicyFormatError``."""
    name, doc = _Parser(text).fragment()
    path = _place(name, doc, base)
    data = copy.deepcopy(base)
    if not path:
        data = fill(doc, data, "(file)")
    else:
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        where = ".".join(str(k) for k in path)
        parent[path[-1]] = fill(doc, parent[path[-1]], where)
    policy_from_plain(data, source)


@pytest.fixture(scope="module")
def base(example_file) -> dict:
    """The example's file as the writer writes it, with a resource in its scene (optional
    fields the doc shows; the example itself has none)."""
    policy = read_policy(example_file)
    battery = Resource("battery", 1.0, 0.0167, 0.00033, ("charge",))
    return policy_to_plain(replace(policy, scene=replace(policy.scene, resources=(battery,))))


EXAMPLES = json_examples(DOC.read_text())


def test_the_doc_has_its_json_examples():
    """Top level, goal, node, concrete state, edge, resource: if extraction broke, every
    example test below would pass on nothing."""
    assert len(EXAMPLES) == 6, [e.splitlines()[0] for e in EXAMPLES]


@pytest.mark.parametrize("example", EXAMPLES, ids=[e.strip().splitlines()[0][:40]
                                                   for e in EXAMPLES])
def test_each_json_example_is_read_by_the_real_reader(example, base):
    check_example(example, base, f"{DOC.name} example")


BROKEN = {
    # name: (text in the doc, its broken form, the field the failure must name)
    "an outcome field misspelt": ('"probability": 0.8', '"prob": 0.8', "prob"),
    "a goal bound of the wrong type": ('"low": [0.35, -0.48, 0.01]', '"low": "0.35 -0.48 0.01"',
                                       "low"),
    "refined as a string": ('"refined": true', '"refined": "yes"', "refined"),
    "a resource field misspelt": ('"per_metre": 0.0167', '"per_meter": 0.0167', "per_meter"),
    "a state field misspelt": ('"held": null | ["can1"', '"holding": null | ["can1"', "holding"),
    "a node id of the wrong type": ('{"id": 0,', '{"id": "0",', "id"),
    "an optional field the reader skips, misspelt": ('"stats": {...}', '"statistics": {...}',
                                                     "statistics"),
}


@pytest.mark.parametrize("change", BROKEN.values(), ids=list(BROKEN))
def test_a_doc_copy_with_a_broken_example_fails_the_check(change, base, tmp_path):
    old, new, field = change
    text = DOC.read_text()
    assert text.count(old) == 1, old
    copy_of_doc = tmp_path / DOC.name
    copy_of_doc.write_text(text.replace(old, new))
    examples = json_examples(copy_of_doc.read_text())
    assert len(examples) == len(EXAMPLES)
    (broken,) = [e for e in examples if e not in EXAMPLES]
    with pytest.raises((DocMismatch, PolicyFormatError), match=rf"\b{field}\b"):
        check_example(broken, base, str(copy_of_doc))
