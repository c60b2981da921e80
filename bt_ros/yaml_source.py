"""Reads YAML while remembering where every key and value came from.

Built on ``yaml.SafeLoader`` (no tag can construct Python objects), with mappings
and sequences constructed as :class:`MarkedDict` / :class:`MarkedList`, which carry
the line and column of each key and value so that every later error can name its
place in the file. Duplicate keys, which PyYAML silently overwrites, are reported.
"""
from __future__ import annotations

import re
from typing import Any, NamedTuple

import yaml

try:  # the C parser is much faster; the constructors stay the safe Python ones
    from yaml import CSafeLoader as _BaseLoader
except ImportError:  # pragma: no cover - pure-Python PyYAML
    from yaml import SafeLoader as _BaseLoader  # type: ignore[assignment]

#: Files larger than this are refused before parsing (trees are small; this bounds work).
MAX_BYTES = 8 * 1024 * 1024


class Mark(NamedTuple):
    """A 1-based position, and for scalars the quoting style (None = plain)."""

    line: int
    column: int
    style: str | None = None


NOWHERE = Mark(0, 0)


class MarkedDict(dict):  # type: ignore[type-arg]
    """A mapping from YAML with the position of itself, its keys and its values."""

    mark: Mark = NOWHERE

    def __init__(self) -> None:
        super().__init__()
        self.key_marks: dict[Any, Mark] = {}
        self.value_marks: dict[Any, Mark] = {}

    def key_mark(self, key: Any) -> Mark:
        return self.key_marks.get(key, self.mark)

    def value_mark(self, key: Any) -> Mark:
        return self.value_marks.get(key, self.key_mark(key))


class MarkedList(list):  # type: ignore[type-arg]
    """A sequence from YAML with the position of itself and of each item."""

    mark: Mark = NOWHERE

    def __init__(self) -> None:
        super().__init__()
        self.item_marks: list[Mark] = []

    def item_mark(self, index: int) -> Mark:
        return self.item_marks[index] if 0 <= index < len(self.item_marks) else self.mark


class YamlProblem(Exception):
    """The text is not YAML we accept; carries the position."""

    def __init__(self, message: str, mark: Mark) -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark


def _mark(node: yaml.Node) -> Mark:
    start = node.start_mark
    style = getattr(node, "style", None) if isinstance(node, yaml.ScalarNode) else None
    return Mark(start.line + 1, start.column + 1, style or None)


class _Loader(_BaseLoader):  # type: ignore[misc, valid-type]
    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.duplicates: list[tuple[str, Mark]] = []


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> MarkedDict:
    loader.flatten_mapping(node)  # YAML merge keys (<<)
    out = MarkedDict()
    out.mark = _mark(node)
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise YamlProblem("a mapping key must be a plain value", _mark(key_node)) from None
        if key in out:
            loader.duplicates.append((f"duplicate key {key!r} (the later value would silently win)", _mark(key_node)))
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_marks[key] = _mark(key_node)
        out.value_marks[key] = _mark(value_node)
    return out


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> MarkedList:
    out = MarkedList()
    out.mark = _mark(node)
    for item in node.value:
        out.append(loader.construct_object(item, deep=True))
        out.item_marks.append(_mark(item))
    return out


def _refuse(loader: _Loader, node: yaml.Node) -> Any:
    raise YamlProblem(
        f"YAML tag {node.tag!r} is not allowed in tree files (only plain data)", _mark(node)
    )


# YAML 1.2 booleans: only true/false. PyYAML follows YAML 1.1, where on/off/yes/no are
# booleans too, which would turn a state machine's `on: SUCCESS` key into True.
_BOOL = "tag:yaml.org,2002:bool"
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != _BOOL]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(_BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))

_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)
_Loader.add_constructor("tag:yaml.org,2002:seq", _construct_sequence)
_Loader.add_constructor(None, _refuse)


def parse(text: str) -> tuple[Any, list[tuple[str, Mark]]]:
    """Parse one YAML document; returns the data and the duplicate-key problems.

    Raises :class:`YamlProblem` for anything that is not plain, acceptable YAML.
    """
    if len(text) > MAX_BYTES:
        raise YamlProblem(f"file is larger than {MAX_BYTES // (1024 * 1024)} MiB", NOWHERE)
    loader = _Loader(text)
    try:
        data = loader.get_single_data()
    except YamlProblem:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = Mark(mark.line + 1, mark.column + 1) if mark else NOWHERE
        problem = exc.problem or "invalid YAML"
        if exc.context:
            problem = f"{exc.context}: {problem}"
        raise YamlProblem(f"invalid YAML: {problem}", where) from None
    except yaml.YAMLError as exc:
        raise YamlProblem(f"invalid YAML: {exc}", NOWHERE) from None
    except RecursionError:
        raise YamlProblem("YAML nesting is too deep", NOWHERE) from None
    finally:
        loader.dispose()
    return data, loader.duplicates
