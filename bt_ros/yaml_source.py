"""Reads YAML while remembering where every key and value came from.

Built on ``yaml.SafeLoader`` (no tag can construct Python objects), with mappings
and sequences constructed as :class:`MarkedDict` / :class:`MarkedList`, which carry
the line and column of each key and value so that every later error can name its
place in the file. Duplicate keys, which PyYAML silently overwrites, are reported.

Tree files are untrusted input, so reading is bounded: the events of the C parser
are composed here, iteratively, counting nodes, nesting and what aliases expand to
and watching a deadline, so that an alias bomb or a deep file is refused at a
position before anything is constructed. A file whose top level names none of the
tree keys is refused without quoting it (it may be a secret, included on purpose).
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import yaml
from yaml.constructor import SafeConstructor
from yaml.events import (
    AliasEvent,
    DocumentEndEvent,
    DocumentStartEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
    StreamEndEvent,
)
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

try:  # the C parser is much faster; composing and constructing stay the safe Python code
    from yaml._yaml import CParser as _Parser
except ImportError:  # pragma: no cover - pure-Python PyYAML
    from yaml.parser import Parser as _PyParser
    from yaml.reader import Reader as _Reader
    from yaml.scanner import Scanner as _Scanner

    class _Parser(_Reader, _Scanner, _PyParser):  # type: ignore[no-redef]
        def __init__(self, stream: str) -> None:
            _Reader.__init__(self, stream)
            _Scanner.__init__(self)
            _PyParser.__init__(self)

_C_PARSER = _Parser.__module__.startswith("yaml._yaml")

#: Files larger than this are refused before parsing (trees are small; this bounds work).
MAX_BYTES = 8 * 1024 * 1024
#: YAML nodes in one file (scalars, lists and mappings, each alias counted once).
MAX_YAML_NODES = 150_000
#: Nodes the file's data has with every alias expanded: what later traversals visit.
MAX_EXPANDED_NODES = 400_000
#: Nesting of lists and mappings (constructing recurses; this stays far from Python's limit).
MAX_YAML_DEPTH = 300
#: How often (in YAML nodes) composing looks at the clock.
_CLOCK_EVERY = 256


class Mark(NamedTuple):
    """A 1-based position, and for scalars the quoting style (None = plain)."""

    line: int
    column: int
    style: str | None = None


NOWHERE = Mark(0, 0)


class MarkedDict(dict):
    """A mapping from YAML with the position of itself, its keys and its values.

    Slots, not an instance dict: a 10,000-node file has about 20,000 of these, and each
    instance dict made creating and freeing one about twice as slow.
    """

    __slots__ = ("mark", "key_marks", "value_marks", "_doc", "__weakref__")
    _doc: LazyMarks

    def __init__(self) -> None:
        super().__init__()
        self.mark: Mark = NOWHERE
        self.key_marks: dict[Any, Mark] = {}
        self.value_marks: dict[Any, Mark] = {}

    def __getattr__(self, name: str) -> Any:
        """The marks of a container the line scanner read without them: see :class:`LazyMarks`."""
        return _lazy_attribute(self, name, _DICT_MARKS)

    def key_mark(self, key: Any) -> Mark:
        return self.key_marks.get(key, self.mark)

    def value_mark(self, key: Any) -> Mark:
        return self.value_marks.get(key, self.key_mark(key))


class MarkedList(list):
    """A sequence from YAML with the position of itself and of each item (slots: see MarkedDict)."""

    __slots__ = ("mark", "item_marks", "_doc", "__weakref__")
    _doc: LazyMarks

    def __init__(self) -> None:
        super().__init__()
        self.mark: Mark = NOWHERE
        self.item_marks: list[Mark] = []

    def __getattr__(self, name: str) -> Any:
        return _lazy_attribute(self, name, _LIST_MARKS)

    def item_mark(self, index: int) -> Mark:
        return self.item_marks[index] if 0 <= index < len(self.item_marks) else self.mark


_DICT_MARKS = ("mark", "key_marks", "value_marks")
_LIST_MARKS = ("mark", "item_marks")


class LazyMarks:
    """The marks of one document the line scanner read without them (issue 11).

    Why: a 10,000-node file has about 70,000 marks and 40,000 dicts and lists of them,
    and making and freeing them cost more than the rest of reading; a load where all
    is well reads none of them. The scanner gives each container it builds a reference
    to this object (``_doc``) instead; the first read of a mark of any of them reads the
    text again with every mark (the same scanner, so the same data) and copies the marks
    onto the document's containers, walking both in step from the root (held weakly:
    the containers point here, and this must not point back).
    """

    __slots__ = ("text", "root", "filled")

    def __init__(self, text: str) -> None:
        self.text = text
        self.root: Any = None  # a weakref.ref to the document's root, once read
        self.filled = False

    def fill(self) -> None:
        if self.filled:
            return
        self.filled = True
        text, self.text = self.text, ""
        root = self.root() if self.root is not None else None
        if root is None:
            return
        from bt_ros.yaml_scan import scan  # it builds on this module's classes
        try:
            full, _ = scan(text, Budget(), lazy=False)  # read once already: within every bound
        except Exception:  # noqa: BLE001 - cannot happen (the same text, the same scanner); never crash a message
            return  # the containers answer NOWHERE (see _lazy_attribute)
        _copy_marks(root, full, self)


def _copy_marks(root: Any, full: Any, doc: LazyMarks) -> None:
    """Gives each container of ``doc`` under ``root`` the marks of its twin under ``full``.

    A container the scanner built with marks (a flow read the first time in its shape) has
    no ``_doc`` and keeps its own (the same). Iterative: nesting is bounded, not the stack.
    """
    pending = [(root, full)]
    pop, push = pending.pop, pending.append
    items, get = dict.items, dict.get
    while pending:
        lazy, twin = pop()
        kind = type(lazy)
        if kind is not type(twin):
            continue
        if getattr(lazy, "_doc", None) is doc:
            if kind is MarkedDict:
                lazy.mark, lazy.key_marks, lazy.value_marks = twin.mark, twin.key_marks, twin.value_marks
            else:
                lazy.mark, lazy.item_marks = twin.mark, twin.item_marks
        if kind is MarkedDict:
            for key, value in items(lazy):
                inner = type(value)
                if inner is MarkedDict or inner is MarkedList:
                    push((value, get(twin, key)))
        else:
            for value, other in zip(lazy, twin):
                inner = type(value)
                if inner is MarkedDict or inner is MarkedList:
                    push((value, other))


#: An attribute as its slot holds it (AttributeError when unset), without ``__getattr__``.
_own = object.__getattribute__


def _lazy_attribute(container: Any, name: str, names: tuple[str, ...]) -> Any:
    """``container.name`` for a mark slot not set yet: fills the document's marks first."""
    if name not in names:
        raise AttributeError(name)
    try:
        doc = container._doc
    except AttributeError:
        raise AttributeError(name) from None
    doc.fill()
    try:
        return _own(container, name)
    except AttributeError:  # not reachable from the document's root any more: no position known
        container.mark = NOWHERE
        if type(container) is MarkedList:
            container.item_marks = []
        else:
            container.key_marks = {}
            container.value_marks = {}
        return _own(container, name)


class _Unusual(Exception):
    """The fast path met something it leaves to the general one (see ``read_plain``)."""


class NeedMarks(Exception):
    """The line scanner, reading without marks, met what needs them (a duplicate key)."""


class YamlProblem(Exception):
    """The text is not YAML we accept; carries the position."""

    def __init__(self, message: str, mark: Mark) -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark


class NotATreeFile(YamlProblem):
    """The file's top level is not a mapping with a tree key; nothing of it is quoted."""


class LoadTimeout(YamlProblem):
    """The deadline of the load passed while this file was read."""


@dataclass
class Budget:
    """What one load may still spend, shared by all its files (one per load: no globals)."""

    nodes: int = MAX_YAML_NODES
    deadline: float | None = None  # a time.monotonic() value
    timeout_s: float = 0.0


def plain(value: Any) -> Any:
    """The data without position bookkeeping: marked mappings and lists as plain dicts and lists."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def timeout_message(seconds: float) -> str:
    return f"loading took longer than {seconds:g} s (the file is too large or too complex)"


def _mark(node: yaml.Node) -> Mark:
    start = node.start_mark
    return Mark(start.line + 1, start.column + 1, (node.style or None) if type(node) is ScalarNode else None)


def _event_mark(event: Any) -> Mark:
    start = event.start_mark
    return Mark(start.line + 1, start.column + 1) if start is not None else Mark(1, 1)


class _Loader(_Parser, SafeConstructor, yaml.resolver.Resolver):
    def __init__(self, stream: str, budget: Budget) -> None:
        _Parser.__init__(self, stream)
        SafeConstructor.__init__(self)
        yaml.resolver.Resolver.__init__(self)
        self.duplicates: list[tuple[str, Mark]] = []
        self.budget = budget

    # -- composing: C parser events -> nodes, bounded ---------------------------
    def compose_single(self) -> Node | None:
        """The document's node graph (None for an empty stream), checking every bound."""
        self.get_event()  # StreamStart
        if self.check_event(StreamEndEvent):
            self.get_event()
            return None
        self.get_event()  # DocumentStart
        node = self._compose_document()
        self.get_event()  # DocumentEnd
        if not self.check_event(StreamEndEvent):
            raise YamlProblem("expected a single document in the file, found another", _event_mark(self.peek_event()))
        return node

    def _compose_document(self) -> Node:
        anchors: dict[str, Node] = {}
        sizes: dict[int, int] = {}  # id(anchored node) -> its expanded size, once complete
        expanded = 0  # nodes so far with every alias expanded
        budget = self.budget
        deadline = budget.deadline
        get_event, resolve = self.get_event, self.resolve
        # each open collection: [node, anchor, expanded before it, pending mapping key or None]
        stack: list[list[Any]] = []
        while True:
            event = get_event()
            kind = type(event)
            if kind is SequenceEndEvent or kind is MappingEndEvent:
                entry = stack.pop()
                node = entry[0]
                node.end_mark = event.end_mark
                if entry[1] is not None:
                    sizes[id(node)] = expanded - entry[2]
            elif kind is AliasEvent:
                target = anchors.get(event.anchor)
                if target is None:
                    raise YamlProblem("an alias (*name) names no anchor (&name) defined before it", _event_mark(event))
                size = sizes.get(id(target))
                if size is None:
                    raise YamlProblem("an alias may not refer to the list or mapping that contains it", _event_mark(event))
                expanded += size
                if expanded > MAX_EXPANDED_NODES:
                    raise YamlProblem(f"aliases here expand the file to more than {MAX_EXPANDED_NODES} nodes",
                                      _event_mark(event))
                node = target
            else:
                budget.nodes -= 1
                expanded += 1
                if budget.nodes < 0:
                    raise YamlProblem(f"the tree has more than {MAX_YAML_NODES} YAML values (its files together)",
                                      _event_mark(event))
                if expanded > MAX_EXPANDED_NODES:
                    raise YamlProblem(f"aliases expand the file to more than {MAX_EXPANDED_NODES} nodes",
                                      _event_mark(event))
                if budget.nodes % _CLOCK_EVERY == 0 and deadline is not None and time.monotonic() > deadline:
                    raise LoadTimeout(timeout_message(budget.timeout_s), _event_mark(event))
                anchor = event.anchor
                if anchor is not None and anchor in anchors:
                    raise YamlProblem("an anchor (&name) is defined twice", _event_mark(event))
                tag = event.tag
                if kind is ScalarEvent:
                    if tag is None or tag == "!":
                        tag = resolve(ScalarNode, event.value, event.implicit)
                    node = ScalarNode(tag, event.value, event.start_mark, event.end_mark, style=event.style)
                    if anchor is not None:
                        anchors[anchor] = node
                        sizes[id(node)] = 1
                elif kind is SequenceStartEvent or kind is MappingStartEvent:
                    cls = SequenceNode if kind is SequenceStartEvent else MappingNode
                    if tag is None or tag == "!":
                        tag = resolve(cls, None, event.implicit)
                    node = cls(tag, [], event.start_mark, None, flow_style=event.flow_style)
                    if anchor is not None:
                        anchors[anchor] = node
                    if len(stack) >= MAX_YAML_DEPTH:
                        raise YamlProblem(f"YAML nested deeper than {MAX_YAML_DEPTH} levels", _event_mark(event))
                    stack.append([node, anchor, expanded - 1, None])
                    continue
                else:  # pragma: no cover - the parser emits no other events inside a document
                    raise YamlProblem(f"unexpected YAML event {kind.__name__}", _event_mark(event))
            # a complete node: attach it to the open collection, or it is the document
            if not stack:
                return node
            parent = stack[-1]
            if type(parent[0]) is SequenceNode:
                parent[0].value.append(node)
            elif parent[3] is None:
                parent[3] = node  # the key; its value comes next
            else:
                parent[0].value.append((parent[3], node))
                parent[3] = None

    # -- the fast path: C parser events -> MarkedDict/MarkedList, in one pass -------
    def read_plain(self) -> Any:
        """The document's data built straight from the events, for plain files.

        Plain: no explicit tag, no merge key (``<<``), nothing a bound refuses and
        nothing the constructor would refuse. On anything else it raises
        :class:`_Unusual` and :func:`parse` reads the text again the general way
        (compose, check, construct), which gives that path's positioned errors; a
        :class:`LoadTimeout` is final. Same data, marks, alias sharing and
        duplicate-key reports as the general way.
        """
        try:
            return self._read_plain()
        except (LoadTimeout, _Unusual):
            raise
        except Exception:  # noqa: BLE001 - a YAML error, a value the constructor refuses: the general way says which
            raise _Unusual from None

    def _read_plain(self) -> Any:
        get_event = self.get_event
        get_event()  # StreamStart
        event = get_event()
        if type(event) is StreamEndEvent:
            return None
        if type(event) is not DocumentStartEvent:
            raise _Unusual
        budget = self.budget
        deadline = budget.deadline
        resolve = self.resolve
        constructors = self.yaml_constructors
        duplicates = self.duplicates
        anchors: dict[str, tuple[Any, Mark, int]] = {}  # name -> (value, mark, expanded size)
        tags: dict[str, str] = {}  # plain scalar text -> its resolved tag
        nodes = budget.nodes
        expanded = 0
        # each open collection: [value, anchor, expanded before it, pending key, its mark, mark]
        stack: list[list[Any]] = []
        value: Any = None
        mark: Mark = NOWHERE
        new_mark, new_dict, new_list = tuple.__new__, dict.__new__, list.__new__  # no __init__ frames
        while True:
            event = get_event()
            kind = type(event)
            if kind is ScalarEvent:
                nodes -= 1
                expanded += 1
                if nodes < 0 or expanded > MAX_EXPANDED_NODES:
                    raise _Unusual
                if nodes % _CLOCK_EVERY == 0 and deadline is not None and time.monotonic() > deadline:
                    raise LoadTimeout(timeout_message(budget.timeout_s), _event_mark(event))
                if event.tag is not None and event.tag != "!":
                    raise _Unusual
                text = event.value
                if event.implicit[0]:
                    tag = tags.get(text)
                    if tag is None:
                        tag = tags[text] = resolve(ScalarNode, text, event.implicit)
                else:
                    tag = _STR
                start = event.start_mark
                mark = new_mark(Mark, (start.line + 1, start.column + 1, event.style or None))
                if tag == _STR:
                    value = text
                elif tag == _NULL:
                    value = None
                elif tag == _BOOL:
                    value = text[0] in "tT"
                elif tag in _PLAIN_TAGS:
                    value = constructors[tag](self, ScalarNode(tag, text, start, event.end_mark))
                else:  # merge keys (<<), the value key (=)
                    raise _Unusual
                anchor = event.anchor
                if anchor is not None:
                    if anchor in anchors:
                        raise _Unusual
                    anchors[anchor] = (value, mark, 1)
            elif kind is MappingStartEvent or kind is SequenceStartEvent:
                nodes -= 1
                expanded += 1
                if nodes < 0 or expanded > MAX_EXPANDED_NODES or len(stack) >= MAX_YAML_DEPTH:
                    raise _Unusual
                if nodes % _CLOCK_EVERY == 0 and deadline is not None and time.monotonic() > deadline:
                    raise LoadTimeout(timeout_message(budget.timeout_s), _event_mark(event))
                if event.tag is not None and event.tag != "!":
                    raise _Unusual
                anchor = event.anchor
                if anchor is not None and anchor in anchors:
                    raise _Unusual
                start = event.start_mark
                container: Any
                if kind is MappingStartEvent:
                    container = new_dict(MarkedDict)
                    container.key_marks = {}
                    container.value_marks = {}
                else:
                    container = new_list(MarkedList)
                    container.item_marks = []
                container.mark = mark = new_mark(Mark, (start.line + 1, start.column + 1, None))
                stack.append([container, anchor, expanded - 1, None, None, mark])
                continue
            elif kind is MappingEndEvent or kind is SequenceEndEvent:
                entry = stack.pop()
                value, mark = entry[0], entry[5]
                if entry[1] is not None:
                    if entry[1] in anchors:  # defined again inside this collection
                        raise _Unusual
                    anchors[entry[1]] = (value, mark, expanded - entry[2])
            elif kind is AliasEvent:
                target = anchors.get(event.anchor)
                if target is None:  # unknown, or the collection that contains it
                    raise _Unusual
                value, mark, size = target
                expanded += size
                if expanded > MAX_EXPANDED_NODES:
                    raise _Unusual
            else:
                raise _Unusual
            if not stack:
                break
            parent = stack[-1]
            container = parent[0]
            if type(container) is MarkedList:
                container.append(value)
                container.item_marks.append(mark)
            elif parent[4] is None:  # the key; its value comes next
                if type(value) is MarkedDict or type(value) is MarkedList:
                    raise _Unusual
                if value in container:
                    duplicates.append((f"duplicate key {value!r} (the later value would silently win)", mark))
                parent[3] = value
                parent[4] = mark
            else:
                key = parent[3]
                container[key] = value
                container.key_marks[key] = parent[4]
                container.value_marks[key] = mark
                parent[4] = None
        if type(value) is not MarkedDict:  # the general way says what a tree file cannot be
            raise _Unusual
        if type(get_event()) is not DocumentEndEvent or type(self.peek_event()) is not StreamEndEvent:
            raise _Unusual
        budget.nodes = nodes
        return value

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        deadline = self.budget.deadline
        if deadline is not None and time.monotonic() > deadline:
            raise LoadTimeout(timeout_message(self.budget.timeout_s), _mark(node))
        try:
            return super().construct_object(node, deep)
        except (YamlProblem, yaml.YAMLError, RecursionError):
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. !!int 'x', a 5000-digit number
            text = str(exc)
            if "digits" in text and "limit" in text:
                raise YamlProblem("number too large (more than 4300 digits)", _mark(node)) from None
            raise YamlProblem(f"this value cannot be read as {_short_tag(node.tag)}", _mark(node)) from None


def _short_tag(tag: str) -> str:
    return "!!" + tag[len("tag:yaml.org,2002:"):] if tag.startswith("tag:yaml.org,2002:") else "its tag"


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> MarkedDict:
    own = sum(1 for key_node, _ in node.value if key_node.tag != "tag:yaml.org,2002:merge")
    loader.flatten_mapping(node)  # YAML merge keys (<<): merged pairs first, then the mapping's own
    own_from = len(node.value) - own
    out = MarkedDict()
    out.mark = _mark(node)
    own_keys: set[Any] = set()
    for index, (key_node, value_node) in enumerate(node.value):
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise YamlProblem("a mapping key must be a plain value", _mark(key_node)) from None
        if index >= own_from:  # a key of its own may override a merged one, not another own one
            if key in own_keys:
                loader.duplicates.append((f"duplicate key {key!r} (the later value would silently win)",
                                          _mark(key_node)))
            own_keys.add(key)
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
_STR = "tag:yaml.org,2002:str"
_NULL = "tag:yaml.org,2002:null"
#: Implicit tags read_plain hands to the constructor (str, null and bool it builds itself).
_PLAIN_TAGS = frozenset({"tag:yaml.org,2002:int", "tag:yaml.org,2002:float", "tag:yaml.org,2002:timestamp"})
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != _BOOL]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(_BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
# YAML 1.2 core-schema floats on top of YAML 1.1's (which need a dot, so `1e3` and
# `5e-1` were strings). Tried after int, so `1` stays an int; `089` stays a string.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+(?:[eE][-+]?[0-9]+)?|[0-9]+\.[0-9]*(?:[eE][-+]?[0-9]+)?|[0-9]+[eE][-+]?[0-9]+)$"),
    list("-+0123456789."),
)

_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)
_Loader.add_constructor("tag:yaml.org,2002:seq", _construct_sequence)
_Loader.add_constructor(None, _refuse)

# PyYAML quotes tokens of the text in some messages ("found undefined alias 'x'");
# those are dropped, keeping its own token names such as '<block end>'.
_QUOTED = re.compile(r"'(?!<[a-z ]+>')(?!\\t')[^']*'|\"[^\"]*\"")


def _sanitised(message: str) -> str:
    return _QUOTED.sub("a token", message)


def _reader_mark(text: str, position: int) -> Mark:
    """Line:column of the ``position``-th UTF-8 byte (what libyaml reports) or character."""
    prefix = text.encode("utf-8", "surrogatepass")[:position].decode("utf-8", "ignore") if _C_PARSER else text[:position]
    line = prefix.count("\n") + 1
    return Mark(line, len(prefix) - (prefix.rfind("\n") + 1) + 1)


def _is_tree_top(node: Node | None, tree_keys: tuple[str, ...]) -> bool:
    return isinstance(node, MappingNode) and any(
        isinstance(k, ScalarNode) and k.value in tree_keys for k, _ in node.value
    )


def parse(text: str, tree_keys: tuple[str, ...] | None = None,
          budget: Budget | None = None, marks: bool = False) -> tuple[Any, list[tuple[str, Mark]]]:
    """Parse one YAML document; returns the data and the duplicate-key problems.

    With ``tree_keys``, a document whose top level is not a mapping with one of them
    raises :class:`NotATreeFile` (an empty document is returned as None). ``budget``
    (nodes left, deadline) may be shared by the files of one load. ``marks``: the caller
    will read positions anyway (a structured kind's parse hook does), so the line scanner
    reads them with the data rather than lazily (see :class:`LazyMarks`). Raises
    :class:`YamlProblem` for anything that is not plain, acceptable YAML, positioned,
    without quoting the text it could not read.
    """
    if len(text) > MAX_BYTES:
        raise YamlProblem(f"file is larger than {MAX_BYTES // (1024 * 1024)} MiB", Mark(1, 1))
    try:  # a lone surrogate (possible in a str, never in a UTF-8 file) would break the C parser
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        before = text[:exc.start]
        raise YamlProblem("invalid YAML: a character that is not valid Unicode (a lone surrogate)",
                          Mark(before.count("\n") + 1, exc.start - (before.rfind("\n") + 1) + 1)) from None
    budget = budget or Budget()
    from bt_ros.yaml_scan import scan  # it builds on this module's classes
    try:  # the block-style subset tree files use, line by line; on anything else, PyYAML
        data, duplicates = scan(text, budget, False) if marks else scan(text, budget)
    except _Unusual:
        pass
    else:
        if tree_keys is not None and not any(isinstance(k, str) and k in tree_keys for k in data):
            raise NotATreeFile("", Mark(1, 1))
        return data, duplicates
    loader = _Loader(text, budget)
    try:
        data = loader.read_plain()
    except _Unusual:
        loader.dispose()
        loader = _Loader(text, budget)  # the general way, from the start (the budget was not spent)
    except LoadTimeout:
        loader.dispose()
        raise
    else:
        loader.dispose()
        if data is not None and tree_keys is not None and not (
                isinstance(data, MarkedDict) and any(isinstance(k, str) and k in tree_keys for k in data)):
            raise NotATreeFile("", Mark(1, 1))
        return data, loader.duplicates
    try:
        node = loader.compose_single()
        if node is None:
            return None, []
        if tree_keys is not None and not _is_tree_top(node, tree_keys):
            raise NotATreeFile("", Mark(1, 1))
        data = loader.construct_document(node)
    except YamlProblem:
        raise
    except yaml.reader.ReaderError as exc:
        # the character is not named: the file may not be a tree file (libyaml checks the
        # whole text before the first key is read), and its position finds it
        raise YamlProblem(f"invalid YAML: a character that is not allowed here ({exc.reason})",
                          _reader_mark(text, exc.position)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = Mark(mark.line + 1, mark.column + 1) if mark else Mark(1, 1)
        problem = exc.problem or "invalid YAML"
        if exc.context:
            problem = f"{exc.context}: {problem}"
        raise YamlProblem(f"invalid YAML: {_sanitised(problem)}", where) from None
    except yaml.YAMLError as exc:
        raise YamlProblem(f"invalid YAML: {_sanitised(str(exc))}", Mark(1, 1)) from None
    except RecursionError:
        raise YamlProblem("YAML nesting is too deep", Mark(1, 1)) from None
    finally:
        loader.dispose()
    return data, loader.duplicates
