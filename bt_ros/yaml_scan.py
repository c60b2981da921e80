"""A line scanner for the block-style YAML that tree files are written in.

Why: PyYAML's C parser turns every token into a Python event object, and those
objects alone cost more than a whole 10,000-node load may (issue 11). Tree files use
a small part of YAML: block mappings and lists by indentation, ``key: value``,
``- item``, flow collections (``{a: 1, b: [x, y]}``, on one line or broken after
their tokens), plain and quoted one-line scalars, comments. :func:`scan` reads
exactly that part into the data :meth:`yaml_source._Loader.read_plain` builds: the
same MarkedDict/MarkedList, scalar values, marks, duplicate-key reports and budget
counting. On anything else (anchors, aliases, tags, block or multi-line scalars,
``?`` keys, merge keys, tabs, CR, control characters, Unicode line separators or a byte
order mark, directives, a second document, odd indentation, escapes it does not handle,
any YAML error) it raises :class:`_Unusual`
and :func:`yaml_source.parse` reads the text with PyYAML, which also gives every
error its positioned message. When in doubt it falls back: a fallback costs time, a
wrong value would be a bug.

Tree files repeat themselves, so the work is cached within one scan: each distinct
line is matched once (its columns, key and scalar are kept), and a one-line flow
collection seen twice in the same shape (the same text but for its quoted scalars)
is rebuilt from a template, once the template's quoted slots are checked to be
exactly the scalars the parser read as quoted.
"""
from __future__ import annotations

import re
import time
import weakref
from typing import Any

from yaml.constructor import SafeConstructor
from yaml.nodes import ScalarNode
from yaml.resolver import Resolver

from bt_ros.yaml_source import (
    _BOOL,
    _CLOCK_EVERY,
    _NULL,
    _PLAIN_TAGS,
    _STR,
    MAX_EXPANDED_NODES,
    MAX_YAML_DEPTH,
    NOWHERE,
    Budget,
    LazyMarks,
    LoadTimeout,
    Mark,
    MarkedDict,
    MarkedList,
    NeedMarks,
    _Loader,
    _Unusual,
    timeout_message,
)


class _Scalars(SafeConstructor, Resolver):
    """Resolves and constructs plain scalars with the loader's own tables (YAML 1.2 bools, floats)."""

    yaml_implicit_resolvers = _Loader.yaml_implicit_resolvers
    yaml_constructors = _Loader.yaml_constructors


_SCALARS = _Scalars()

# Printable ASCII and newlines: the characters the scanner reads in an ASCII text; in
# others also YAML's printable characters beyond ASCII but for the line and paragraph
# separators and the byte order mark (libyaml counts columns in characters, as str does).
_PRINTABLE = bytes([10, *range(32, 127)])
_ODD = re.compile("[^\n -~\xa0-\u2027\u202a-\ud7ff\ue000-\ufefe\uff00-\ufffd\U00010000-\U0010ffff]")
# A document marker or directive at the start of a line.
_MARKER = re.compile(r"^(?:---|\.\.\.|%)", re.M)
_BLANK_LINES = re.compile(r"(?:[ ]*(?:#[^\n]*)?\n)*")

# The texts below never contain '\n' (their classes exclude it): they match within a line.
_SQ = r"'[^'\n]*(?:''[^'\n]*)*'"
_DQ = r'"[^"\\\n]*(?:\\[\\"/ntr0][^"\\\n]*)*"'
# Plain scalars, conservatively: no indicator first (a '-' only before a non-space), in
# block context no ': ', ' :' or ' #' inside; in flow context no ',[]{}' and no ':' before
# one of them either. Words separated by spaces; a word's ':' runs are followed by more word.
_WORD_BLOCK = r"[^ :\n]*(?::+[^ :\n]+)*"
_PLAIN_BLOCK = (r"(?>(?:[^ \-?:,\[\]{}#&*!|>'\"%@`\n]|-(?=[^ \n]))" + _WORD_BLOCK
                + r"(?: +[^ #:\n]" + _WORD_BLOCK + r")*)")
_WORD_FLOW = r"[^ :,\[\]{}\n]*(?::+[^ :,\[\]{}\n]+)*"
_PLAIN_FLOW = (r"(?>(?:[^ \-?:,\[\]{}#&*!|>'\"%@`\n]|-(?=[^ ,\[\]{}\n]))" + _WORD_FLOW
               + r"(?: +[^ #:,\[\]{}\n]" + _WORD_FLOW + r")*)")

# One line: indentation, a '- ' entry and any further ones, a key with its ':', a value, a comment.
_LINE = re.compile(
    r"( *)"                                                             # 1 indentation
    r"(?:(-(?: +|$))((?:-(?: +|$))*))?"                                 # 2 '- ', 3 more of them
    r"(?:(" + _PLAIN_BLOCK + "|" + _SQ + "|" + _DQ + r")( *:(?: +|$)))?"  # 4 a key, 5 its ':'
    r"(?:(" + _SQ + r")|(" + _DQ + r")|([\[{].*)|(" + _PLAIN_BLOCK + r"))?"  # 6-9 a value
    r" *(?:(?<![^ \n])#.*)?$"
)
_FLOW_SCALAR = re.compile(r"(" + _SQ + r")|(" + _DQ + r")|(" + _PLAIN_FLOW + r")")
_SPACES = re.compile(r" *")
# A flow text's quoted scalars, left to right: the text split at them (they at odd indexes).
_QUOTED_SPLIT = re.compile("(" + _SQ + "|" + _DQ + ")").split
# A one-line flow collection's tokens, every character in one (the last alternative takes
# what no other does): spaces before it, and 'key: value' (or 'key: ' before a collection), or
# another token.
_FLOW_SCALARS = "(?:" + _SQ + "|" + _DQ + "|" + _PLAIN_FLOW + ")"
_FLOW_ENTRIES = re.compile(r"( *)(?:(" + _FLOW_SCALARS + r")(: +)(" + _FLOW_SCALARS + r")?|("
                           + _FLOW_SCALARS + r"|[\[\]{},]|#.*|.))")
_TAIL = re.compile(r" *(?:(?<![^ ])#.*)?$")
_ESCAPE = re.compile(r"\\(.)")
_ESCAPES = {"\\": "\\", '"': '"', "/": "/", "n": "\n", "t": "\t", "r": "\r", "0": "\0"}
#: Longer lines, flow collections (over lines) and keys are left to PyYAML (its deadline
#: checks, its key limit).
_MAX_LINE = 2_000
_MAX_FLOW = 10_000
_MAX_KEY = 1_000

_new_mark, _new_dict, _new_list = tuple.__new__, dict.__new__, list.__new__
#: list.append called on a MarkedList without an attribute lookup (its __getattr__, for the lazy
#: marks, makes every attribute of it slower to find).
_list_append = list.append
_MISSING = object()


def _unescape(body: str) -> str:
    return _ESCAPE.sub(lambda m: _ESCAPES[m.group(1)], body) if "\\" in body else body


def _plain(text: str, cache: dict[str, Any]) -> Any:
    """The value of a plain scalar, as read_plain gives it (cached: values are immutable)."""
    try:
        return cache[text]
    except KeyError:
        pass
    tag = _SCALARS.resolve(ScalarNode, text, (True, False))
    if tag == _STR:
        value: Any = text
    elif tag == _NULL:
        value = None
    elif tag == _BOOL:
        value = text[0] in "tT"
    elif tag in _PLAIN_TAGS:
        try:
            value = _SCALARS.yaml_constructors[tag](_SCALARS, ScalarNode(tag, text))
        except Exception:  # noqa: BLE001 - e.g. a number of more than 4300 digits: the general way says so
            raise _Unusual from None
    else:  # merge keys (<<), the value key (=)
        raise _Unusual
    cache[text] = value
    return value


def _new_map(mark: Mark) -> MarkedDict:
    out = _new_dict(MarkedDict)
    out.key_marks = {}
    out.value_marks = {}
    out.mark = mark
    return out


def _new_seq(mark: Mark) -> MarkedList:
    out = _new_list(MarkedList)
    out.item_marks = []
    out.mark = mark
    return out


class _Flow:
    """A flow collection, read by recursive descent; counts its nodes.

    It may span lines (breaks between tokens, comments after them), each further line
    indented more than the block collection it is in; a scalar must end on its line.
    """

    __slots__ = ("lines", "index", "line", "base", "indent", "cache", "duplicates", "nodes", "chars")

    def __init__(self, lines: list[str], line: str, base: int, lineno: int, indent: int,
                 cache: dict[str, Any], duplicates: list[tuple[str, Mark]]) -> None:
        self.lines = lines  # the text's lines
        self.index = lineno - 1  # of the line being read
        self.line = line  # that line from column ``base`` on
        self.base = base
        self.indent = indent  # further lines must be indented more than this
        self.cache = cache
        self.duplicates = duplicates
        self.nodes = 0
        self.chars = len(line)

    def skip(self, pos: int) -> int:
        """Past spaces, and past the line's end or a comment to the next token on a later line."""
        line = self.line
        pos = _SPACES.match(line, pos).end()  # type: ignore[union-attr]
        while pos == len(line) or (line[pos] == "#" and (pos == 0 or line[pos - 1] == " ")):
            self.index += 1
            if self.index >= len(self.lines):
                raise _Unusual
            self.line = line = self.lines[self.index]
            self.base = 0
            self.chars += len(line)
            if self.chars > _MAX_FLOW:
                raise _Unusual
            pos = _SPACES.match(line).end()  # type: ignore[union-attr]
            if pos < len(line) and line[pos] != "#" and pos <= self.indent:
                raise _Unusual
        return pos

    def scalar(self, pos: int) -> tuple[Any, Mark, int]:
        m = _FLOW_SCALAR.match(self.line, pos)
        if m is None:
            raise _Unusual
        self.nodes += 1
        sq, dq, plain = m.groups()
        where = (self.index + 1, self.base + pos + 1)
        if plain is not None:
            return _plain(plain, self.cache), _new_mark(Mark, (*where, None)), m.end()
        if sq is not None:
            return sq[1:-1].replace("''", "'"), _new_mark(Mark, (*where, "'")), m.end()
        return _unescape(dq[1:-1]), _new_mark(Mark, (*where, '"')), m.end()

    def node(self, pos: int, depth: int) -> tuple[Any, Mark, int]:
        pos = self.skip(pos)
        opener = self.line[pos]
        if opener == "{" or opener == "[":
            return self.collection(pos, depth)
        return self.scalar(pos)

    def collection(self, pos: int, depth: int) -> tuple[Any, Mark, int]:
        """The collection opening at ``pos``; ``depth`` collections are open around it."""
        if depth >= MAX_YAML_DEPTH:
            raise _Unusual
        self.nodes += 1
        mark = _new_mark(Mark, (self.index + 1, self.base + pos + 1, None))
        is_map = self.line[pos] == "{"
        closer = "}" if is_map else "]"
        out: Any = _new_map(mark) if is_map else _new_seq(mark)
        pos = self.skip(pos + 1)
        if self.line[pos] == closer:
            return out, mark, pos + 1
        while True:
            if is_map:
                start = pos
                key, key_mark, pos = self.scalar(pos)
                if self.line[pos:pos + 2] != ": ":  # '{a:1}', '{a}', '{a :b}' and such: PyYAML's
                    raise _Unusual
                if pos - start > _MAX_KEY:
                    raise _Unusual
                if key in out:
                    self.duplicates.append((f"duplicate key {key!r} (the later value would silently win)", key_mark))
                value, value_mark, pos = self.node(pos + 2, depth + 1)
                out[key] = value
                out.key_marks[key] = key_mark
                out.value_marks[key] = value_mark
            else:
                value, value_mark, pos = self.node(pos, depth + 1)
                out.append(value)
                out.item_marks.append(value_mark)
            pos = self.skip(pos)
            here = self.line[pos]
            if here == closer:
                return out, mark, pos + 1
            if here != ",":
                raise _Unusual
            pos = self.skip(pos + 1)
            if self.line[pos] in "]},":  # a trailing or doubled comma
                raise _Unusual


def _scalar_value(token: str, cache: dict[str, Any]) -> tuple[Any, str | None]:
    """A flow token's scalar value and style (quoted or plain); refuses what is no scalar."""
    first = token[0]
    if first == "'":
        if len(token) < 2:
            raise _Unusual
        return token[1:-1].replace("''", "'"), "'"
    if first == '"':
        if len(token) < 2:
            raise _Unusual
        return _unescape(token[1:-1]), '"'
    if first in "?&*!|>%@`:" or token == "-":  # what no other alternative took
        raise _Unusual
    try:
        return cache[token], None
    except KeyError:
        return _plain(token, cache), None


def _flow_line(flow: str, start: int, lineno: int, depth: int, cache: dict[str, Any],
               duplicates: list[tuple[str, Mark]]) -> tuple[Any, Mark, int] | None:
    """The flow collection ``flow`` (the rest of a line from column ``start`` on) and its node
    count; None when it goes on past the line (:class:`_Flow` reads that)."""
    # each open collection: [collection, is mapping, expecting, key, key mark, mark, still empty];
    # expecting: 0 a key, 2 a value or item, 3 a ',' or the closing bracket
    open_: list[list[Any]] = []
    nodes = 0
    pos = 0
    top: Any = None
    result: Any = None
    new_mark = _new_mark
    for spaces, key, colon, entry, token in _FLOW_ENTRIES.findall(flow):
        here = pos + len(spaces)
        if result is not None:  # after the collection: only a comment
            if token[:1] == "#" and spaces:
                break
            raise _Unusual
        if key:  # 'key: value' or 'key: ' before a collection
            pos = here + len(key) + len(colon)
            if top is None or top[2] != 0:
                raise _Unusual  # 'key: value' in a list (a single-pair mapping), or out of place
            if len(key) > _MAX_KEY:
                raise _Unusual
            # a key or value token is a whole scalar (its regex group allows no other token);
            # the cache holds only plain scalars' texts, which no quoted token equals
            key_value = cache.get(key, _MISSING)
            if key_value is _MISSING:
                key_value, style = _scalar_value(key, cache)
            else:
                style = None
            key_mark = new_mark(Mark, (lineno, start + here + 1, style))
            collection = top[0]
            if key_value in collection:
                duplicates.append((f"duplicate key {key_value!r} (the later value would silently win)", key_mark))
            top[6] = False
            if not entry:
                nodes += 1
                top[2] = 2
                top[3] = key_value
                top[4] = key_mark
                continue
            first = entry[0]
            if first == "'":
                value, style = entry[1:-1].replace("''", "'"), "'"
            else:
                value = cache.get(entry, _MISSING)
                if value is _MISSING:
                    value, style = _scalar_value(entry, cache)
                else:
                    style = None
            nodes += 2
            collection[key_value] = value
            collection.key_marks[key_value] = key_mark
            collection.value_marks[key_value] = new_mark(Mark, (lineno, start + pos + 1, style))
            pos += len(entry)
            top[2] = 3
            continue
        pos = here + len(token)
        first = token[0]
        if first == "{" or first == "[":
            if top is not None and top[2] != 2:
                raise _Unusual  # a collection as a key, or where a ',' belongs
            if depth + len(open_) >= MAX_YAML_DEPTH:
                raise _Unusual
            nodes += 1
            mark = new_mark(Mark, (lineno, start + here + 1, None))
            is_map = first == "{"
            top = [_new_map(mark) if is_map else _new_seq(mark), is_map, 0 if is_map else 2, None, None, mark, True]
            open_.append(top)
            continue
        if top is None:  # pragma: no cover - the line's value starts with a bracket
            raise _Unusual
        if first == "}" or first == "]":
            if top[1] != (first == "}") or (top[2] != 3 and not top[6]):
                raise _Unusual  # the other bracket, '{a: }', a trailing ','
            open_.pop()
            value, mark = top[0], top[5]
            if not open_:
                result = (value, mark)
                continue
            top = open_[-1]
            if top[2] != 2:  # pragma: no cover - a collection opens only where a value goes
                raise _Unusual
        elif first == ",":
            if top[2] != 3:
                raise _Unusual
            top[2] = 0 if top[1] else 2
            continue
        elif first == "#":
            if not spaces:
                raise _Unusual
            return None  # a comment: the collection goes on on the next line
        else:  # a scalar: a list's item ('{a}' and such: a key without ': ')
            if top[1] or top[2] != 2:
                raise _Unusual
            value, style = _scalar_value(token, cache)
            nodes += 1
            mark = new_mark(Mark, (lineno, start + here + 1, style))
        # a value (a scalar, or a collection just closed) for the open collection
        collection = top[0]
        if top[1]:
            key_value = top[3]
            collection[key_value] = value
            collection.key_marks[key_value] = top[4]
            collection.value_marks[key_value] = mark
        else:
            collection.append(value)
            collection.item_marks.append(mark)
            top[6] = False
        top[2] = 3
    if result is None:
        return None  # the line ends inside the collection
    return result[0], result[1], nodes


def _start_line(text: str) -> int:
    """The index of the first line to read: after a leading '---' line, the only marker allowed."""
    if not (text.startswith(("---", "...", "%")) or "\n---" in text or "\n..." in text or "\n%" in text):
        return 0
    marker = _MARKER.search(text)
    assert marker is not None
    start = marker.start()
    end = start + 4
    if (text[start:end] != "---\n" or _BLANK_LINES.fullmatch(text, 0, start) is None
            or _MARKER.search(text, end) is not None):
        raise _Unusual
    return text.count("\n", 0, start) + 1



def scan(text: str, budget: Budget, lazy: bool = True) -> tuple[MarkedDict, list[tuple[str, Mark]]]:
    """The data of a tree file in the subset above and its duplicate-key problems.

    Raises :class:`_Unusual` for anything outside the subset (nothing is spent from
    ``budget`` then) and :class:`LoadTimeout` when the budget's deadline passes.
    ``lazy``: the block collections and the flow collections rebuilt from a template get
    no marks, only a :class:`LazyMarks` that reads them when first asked for (a file
    with a duplicate key is read again with marks, which report it).
    """
    if lazy:
        try:
            return _scan(text, budget, True)
        except NeedMarks:
            pass
    return _scan(text, budget, False)


def _scan(text: str, budget: Budget, lazy: bool) -> tuple[MarkedDict, list[tuple[str, Mark]]]:
    """:func:`scan`; lazy, it raises :class:`NeedMarks` at a duplicate key."""
    if text.isascii():
        if text.encode("ascii").translate(None, _PRINTABLE):
            raise _Unusual  # tabs, CR, control characters
    elif _ODD.search(text) is not None:
        raise _Unusual  # those, or what YAML does not print, breaks lines with, or a BOM
    lines = text.split("\n")
    lineno = _start_line(text)
    duplicates: list[tuple[str, Mark]] = []
    cache: dict[str, Any] = {}  # plain scalar text -> its value
    flows: dict[str, Any] = {}  # one-line flow skeleton -> (nodes, nesting, shape, slots) once seen twice
    rows: dict[str, tuple[Any, ...]] = {}  # a line's text -> what _row makes of it
    nodes = budget.nodes
    floor = max(0, nodes - MAX_EXPANDED_NODES)
    clock = nodes - _CLOCK_EVERY
    deadline = budget.deadline
    # each open block collection: [column, container, is mapping, slot open, key, key mark,
    # column and line of the empty value's mark]; at the bottom the document itself
    doc = LazyMarks(text) if lazy else None
    document: list[Any] = [-1, None, None, True, None, None, 0, 0, doc]
    stack: list[list[Any]] = [document]
    new_mark, new_dict, new_list = _new_mark, _new_dict, _new_list
    key_mark: Mark | None = None  # (lazy: none)
    mark: Mark = NOWHERE
    numbered = iter(lines)
    for _ in range(lineno):
        next(numbered)
    for line in numbered:
        lineno += 1
        row = rows.get(line)
        parts = None  # the line split at its quoted scalars, when it was
        if row is None:
            if "'" in line or '"' in line:  # a line that differs from others in its quotes only?
                parts = _QUOTED_SPLIT(line)
                skeleton = "\0".join(parts[0::2])
                row = rows.get(skeleton)
                if row is None or len(line) > _MAX_LINE:
                    row = _row(line, cache)
                    # kept for lines of this skeleton when the quotes are all in a flow value
                    # (the block part before it, matched the same, gives the same row)
                    if row and row[8] == 2 and len(parts[0]) >= row[0] + row[1] + row[6]:
                        rows[skeleton] = row
                    else:
                        rows[line] = row
            else:
                row = rows[line] = _row(line, cache)
        if not row:
            continue  # blank or comment
        column, dash, extra, keyed, key_value, key_style, offset, empty, kind, value, style = row
        if nodes <= clock:
            clock = nodes - _CLOCK_EVERY
            if nodes < floor:
                raise _Unusual  # the general way refuses it, positioned
            if deadline is not None and time.monotonic() > deadline:
                raise LoadTimeout(timeout_message(budget.timeout_s), new_mark(Mark, (lineno, 1, None)))
        if dash:
            if extra:
                for col in extra:  # '- - x': each '-' but the last opens an item that holds a list
                    nodes = _item(stack, col, lineno, nodes)
            top = stack[-1]  # the list to add an item to: _list_at, inline (one '- ' a line)
            while top[0] > column:
                stack.pop()
                if top[3]:
                    nodes = _close_slot(top, nodes)
                top = stack[-1]
            if top[0] == column and top[2] is False:
                if top[3]:
                    nodes = _close_slot(top, nodes)
            else:
                top = _open(stack, top, column, False, lineno)
                nodes -= 1
            top[6] = column + 2  # where an empty item is marked
            top[7] = lineno
            column += dash
            if keyed:  # '- key: ...': the item is a mapping at the key's column
                if len(stack) > MAX_YAML_DEPTH:
                    raise _Unusual
                nodes -= 1
                container = new_dict(MarkedDict)
                items = top[1]
                _list_append(items, container)
                if doc is None:
                    mark = new_mark(Mark, (lineno, column + 1, None))
                    container.key_marks = {}
                    container.value_marks = {}
                    container.mark = mark
                    items.item_marks.append(mark)
                else:
                    container._doc = doc
                top = [column, container, True, False, None, None, 0, 0, doc]
                stack.append(top)
            else:
                top[3] = True
        else:  # a key
            top = stack[-1]
            while top[0] > column:
                stack.pop()
                if top[3]:
                    nodes = _close_slot(top, nodes)
                top = stack[-1]
            if top[0] == column and top[2] is False:  # a list at a key's column ends there
                stack.pop()
                if top[3]:
                    nodes = _close_slot(top, nodes)
                top = stack[-1]
            if top[0] == column and top[2]:
                if top[3]:
                    nodes = _close_slot(top, nodes)
            else:
                top = _open(stack, top, column, True, lineno)
                nodes -= 1
        if keyed:
            nodes -= 1
            container = top[1]
            if doc is None:
                key_mark = new_mark(Mark, (lineno, column + 1, key_style))
            if key_value in container:
                if doc is not None:
                    raise NeedMarks
                duplicates.append((f"duplicate key {key_value!r} (the later value would silently win)",
                                   key_mark))  # type: ignore[arg-type]  # set: not lazy
            if not kind:
                top[3] = True
                top[4] = key_value
                top[5] = key_mark
                top[6] = column + empty
                top[7] = lineno
                continue
        start = column + offset
        # the value on this line, for the key or the '- ' before it
        if kind == 1:  # a scalar
            nodes -= 1
            if doc is None:
                mark = new_mark(Mark, (lineno, start + 1, style))
        elif kind == 2:  # a flow collection
            # this line's: the row's when the row is this line's own (no quotes: keyed by the line);
            # a line with quotes may share the row of another line of the same skeleton
            flow = value if parts is None else line[start:]
            if flow == "{}":
                nodes -= 1
                value = new_dict(MarkedDict)
                if doc is None:
                    mark = new_mark(Mark, (lineno, start + 1, None))
                    value.key_marks = {}
                    value.value_marks = {}
                    value.mark = mark
                else:
                    value._doc = doc
            elif flow == "[]":
                nodes -= 1
                value = new_list(MarkedList)
                if doc is None:
                    mark = new_mark(Mark, (lineno, start + 1, None))
                    value.item_marks = []
                    value.mark = mark
                else:
                    value._doc = doc
            else:
                # a flow seen before in the same shape is rebuilt from its template: the same
                # text but for its quoted scalars, which fill the template's slots
                if parts is not None and len(parts[0]) >= start:  # the line's split: its quotes all in the flow
                    # the key is the line's skeleton (made above), not the flow's: it names the flow's
                    # skeleton as well (the same row), and never starts with '{' or '[' as those do
                    quoted = parts[1::2]
                elif "'" in flow or '"' in flow:
                    flow_parts = _QUOTED_SPLIT(flow)
                    skeleton = "\0".join(flow_parts[0::2])  # the text without its quoted scalars
                    quoted = flow_parts[1::2]
                else:
                    skeleton = flow
                    quoted = []
                known = flows.get(skeleton)
                value = None
                if known and known[1] < MAX_YAML_DEPTH - len(stack):
                    try:
                        if doc is None:
                            shifts = [0]
                            for scalar in quoted:
                                shifts.append(shifts[-1] + len(scalar) - 2)
                            value, mark = _build(known[2], lineno, start, shifts, quoted)
                        else:
                            value = _build_lazy(known[3], quoted, doc)
                        nodes -= known[0]
                    except _OtherQuote:  # "x" where the template has 'x': read it
                        value = None
                if value is None:
                    reported = len(duplicates)
                    one_line = _flow_line(flow, start, lineno, len(stack) - 1, cache, duplicates)
                    if duplicates and doc is not None:
                        raise NeedMarks
                    if one_line is not None:
                        value, mark, used = one_line
                        nodes -= used
                        if skeleton not in flows:
                            flows[skeleton] = None  # seen once
                        elif flows[skeleton] is None and len(duplicates) == reported:  # twice: a template
                            spans = []
                            at = 1
                            for n, part in enumerate(_QUOTED_SPLIT(flow)):
                                if n % 2:
                                    spans.append((at, len(part)))
                                at += len(part)
                            try:
                                height, shape = _template(value, mark, start, spans)
                                flows[skeleton] = (used, height, shape, _recipe(shape))
                            except ValueError:  # the expression's quotes are not the parser's
                                flows[skeleton] = False
                    else:
                        del duplicates[reported:]
                        reader = _Flow(lines, flow, start, lineno, top[0], cache, duplicates)
                        value, mark, end = reader.collection(0, len(stack) - 1)
                        if _TAIL.match(reader.line, end) is None:
                            raise _Unusual
                        if duplicates and doc is not None:
                            raise NeedMarks
                        nodes -= reader.nodes
                        for _ in range(reader.index + 1 - lineno):  # the lines it continued on
                            next(numbered)
                        lineno = reader.index + 1
        else:
            continue  # '- ' alone: the item comes on the next lines, or is empty
        container = top[1]
        if keyed:
            container[key_value] = value
            if doc is None:
                container.key_marks[key_value] = key_mark
                container.value_marks[key_value] = mark
        else:
            _list_append(container, value)
            if doc is None:
                container.item_marks.append(mark)
            top[3] = False
    while len(stack) > 1:
        top = stack.pop()
        if top[3]:
            nodes = _close_slot(top, nodes)
    root = document[1]
    if type(root) is not MarkedDict or nodes < floor:
        raise _Unusual
    if doc is not None:
        doc.root = weakref.ref(root)
    budget.nodes = nodes
    return root, duplicates


def _template(value: Any, mark: Mark, start: int, spans: list[tuple[int, int]]) -> tuple[int, Any]:
    """The nesting and the shape of a one-line flow collection read at column ``start``, to rebuild it.

    ``spans`` are the (column, length) of the quoted scalars the regular expression found; in
    the shape each is a slot, and each column is that of the skeleton (every quoted scalar
    written as '' or "") with the number of quoted scalars before it. Raises ValueError when
    the spans are not exactly the values the parser read as quoted (then no template is kept).
    Every other scalar is immutable, so rebuilt collections share them.
    """
    def place(column: int) -> tuple[int, int]:
        before = 0
        shift = 0
        for span_column, length in spans:
            if span_column >= column:
                break
            before += 1
            shift += length - 2
        return column - shift, before

    def walk(value: Any, mark: Mark) -> tuple[int, Any]:
        column, before = place(mark[1] - start)
        if type(value) is MarkedDict:
            entries = []
            for k, v in value.items():
                key_mark = value.key_marks[k]
                if key_mark[2] is not None:  # a quoted key: its text decides duplicates
                    raise ValueError
                entries.append((k, *place(key_mark[1] - start), walk(v, value.value_marks[k])))
            return 1 + max((e[3][0] for e in entries), default=0), (True, column, before, entries)
        if type(value) is MarkedList:
            items = [walk(v, value.item_marks[i]) for i, v in enumerate(value)]
            return 1 + max((e[0] for e in items), default=0), (False, column, before, items)
        slot = -1
        if mark[2] is not None:
            if before >= len(spans) or spans[before][0] != mark[1] - start:
                raise ValueError
            slot = before
            quoted.append(slot)
        return 0, (None, column, before, mark[2], value, slot)

    quoted: list[int] = []
    height, shape = walk(value, mark)
    if quoted != list(range(len(spans))):
        raise ValueError
    return height, shape


class _OtherQuote(Exception):
    """A flow text's quoted scalar is quoted otherwise than its template's."""


def _slot(scalar: str, style: str) -> str:
    if scalar[0] != style:
        raise _OtherQuote
    return scalar[1:-1].replace("''", "'") if style == "'" else _unescape(scalar[1:-1])


def _build(shape: Any, lineno: int, start: int, shifts: list[int], quoted: list[str]) -> tuple[Any, Mark]:
    """A new copy of a flow collection from its shape: on line ``lineno`` at column ``start``,
    with these quoted scalars (``shifts[k]``: how much longer than '' the first k of them are)."""
    kind = shape[0]
    mark = _new_mark(Mark, (lineno, start + shape[1] + shifts[shape[2]], None))
    out: Any
    if kind:
        out = _new_dict(MarkedDict)
        out.mark = mark
        out.key_marks = key_marks = {}
        out.value_marks = value_marks = {}
        for key, column, before, (_, child) in shape[3]:
            if child[0] is None:
                slot = child[5]
                if slot < 0:
                    out[key] = child[4]
                else:
                    out[key] = _slot(quoted[slot], child[3])
                value_marks[key] = _new_mark(Mark, (lineno, start + child[1] + shifts[child[2]], child[3]))
            else:
                out[key], value_marks[key] = _build(child, lineno, start, shifts, quoted)
            key_marks[key] = _new_mark(Mark, (lineno, start + column + shifts[before], None))
    else:
        out = _new_list(MarkedList)
        out.mark = mark
        out.item_marks = item_marks = []
        for _, child in shape[3]:
            if child[0] is None:
                slot = child[5]
                _list_append(out, child[4] if slot < 0 else _slot(quoted[slot], child[3]))
                item_marks.append(_new_mark(Mark, (lineno, start + child[1] + shifts[child[2]], child[3])))
            else:
                value, child_mark = _build(child, lineno, start, shifts, quoted)
                _list_append(out, value)
                item_marks.append(child_mark)
    return out, mark


def _recipe(shape: Any) -> tuple[bool, list[tuple[Any, int, Any]]]:
    """What :func:`_build_lazy` builds from: a template's shape without the marks' columns.

    (is mapping, entries); an entry is (key or None, how, what): how 0, the value ``what``
    (immutable, shared); 1, the quoted slot ``what`` = (slot, style); 2, a collection of
    only those two, built inline (``what`` is its recipe); 3, any other collection (its
    recipe, built by a call).
    """
    entries: list[tuple[Any, int, Any]] = []
    children = ([(key, child) for key, _, _, (_, child) in shape[3]] if shape[0]
                else [(None, child) for _, child in shape[3]])
    for key, child in children:
        if child[0] is None:
            entries.append((key, 0, child[4]) if child[5] < 0 else (key, 1, (child[5], child[3])))
        else:
            inner = _recipe(child)
            entries.append((key, 2 if all(how < 2 for _, how, _ in inner[1]) else 3, inner))
    return shape[0], entries


def _build_lazy(recipe: tuple[bool, list[tuple[Any, int, Any]]], quoted: list[str], doc: LazyMarks) -> Any:
    """:func:`_build` without marks, from the shape's :func:`_recipe`: the collections get
    ``doc``, which reads the marks when asked."""
    is_map, entries = recipe
    out: Any = _new_dict(MarkedDict) if is_map else _new_list(MarkedList)
    out._doc = doc
    value: Any
    for key, how, what in entries:
        if how == 0:
            value = what
        elif how == 1:
            value = _slot(quoted[what[0]], what[1])
        elif how == 2:  # a collection of scalars (``queue: [SUCCESS]``), without a call
            inner_map, inner = what
            value = _new_dict(MarkedDict) if inner_map else _new_list(MarkedList)
            value._doc = doc
            for inner_key, inner_how, inner_what in inner:
                item = inner_what if inner_how == 0 else _slot(quoted[inner_what[0]], inner_what[1])
                if inner_map:
                    value[inner_key] = item
                else:
                    _list_append(value, item)
        else:
            value = _build_lazy(what, quoted, doc)
        if is_map:
            out[key] = value
        else:
            _list_append(out, value)
    return out


def _row(line: str, cache: dict[str, Any]) -> tuple[Any, ...]:
    """What ``scan`` needs of a line, worked out once per distinct line (tree files repeat lines).

    () for a blank or comment line; else (column of its last '-' or of its key, length of
    that '- ', columns of the '-' before it, whether it has a key, the key's value and style,
    where the value starts after the key or '- ', where an empty value is marked after the
    key, 0/1/2 for no value, a scalar or a flow collection, the value or the flow's text, the
    scalar's style). Raises :class:`_Unusual` for a line outside the subset.
    """
    if len(line) > _MAX_LINE:
        raise _Unusual  # a line this long is read faster by libyaml (and between deadline checks)
    m = _LINE.match(line)
    if m is None:
        raise _Unusual
    indent, dash, dashes, key, colon, sq, dq, flow, plain = m.groups("")
    if not dash and not key:
        if sq or dq or flow or plain:
            raise _Unusual  # a value alone on its line (a continuation, a top-level scalar)
        return ()
    column = len(indent)
    extra: tuple[int, ...] = ()
    if dashes:
        full = dash + dashes
        columns = [column + i for i, ch in enumerate(full) if ch == "-"]
        extra = tuple(columns[:-1])
        dash = full[columns[-1] - column:]
        column = columns[-1]
    key_value: Any = None
    key_style: str | None = None
    offset = empty = 0
    if key:
        if len(key) + len(colon) > _MAX_KEY:
            raise _Unusual  # libyaml's limit for a key: the general way says so
        first = key[0]
        if first == "'":
            key_value, key_style = key[1:-1].replace("''", "'"), "'"
        elif first == '"':
            key_value, key_style = _unescape(key[1:-1]), '"'
        else:
            key_value = _plain(key, cache)
        offset = len(key) + len(colon)
        empty = len(key) + colon.index(":") + 2
    if plain:
        return column, len(dash), extra, bool(key), key_value, key_style, offset, empty, 1, _plain(plain, cache), None
    if sq:
        return column, len(dash), extra, bool(key), key_value, key_style, offset, empty, 1, sq[1:-1].replace("''", "'"), "'"
    if dq:
        return column, len(dash), extra, bool(key), key_value, key_style, offset, empty, 1, _unescape(dq[1:-1]), '"'
    if flow:
        return column, len(dash), extra, bool(key), key_value, key_style, offset, empty, 2, flow, None
    return column, len(dash), extra, bool(key), key_value, key_style, offset, empty, 0, None, None


def _list_at(stack: list[list[Any]], column: int, lineno: int, nodes: int) -> tuple[list[Any], int]:
    """The list a '- ' at ``column`` adds an item to: the open one at that column (its
    pending item closed), else a new one; and the node budget left."""
    top = stack[-1]
    while top[0] > column:
        stack.pop()
        if top[3]:
            nodes = _close_slot(top, nodes)
        top = stack[-1]
    if top[0] == column and top[2] is False:
        if top[3]:
            nodes = _close_slot(top, nodes)
    else:
        top = _open(stack, top, column, False, lineno)
        nodes -= 1
    return top, nodes


def _item(stack: list[list[Any]], column: int, lineno: int, nodes: int) -> int:
    """A '- ' entry at ``column`` followed by another on its line: a new list item holding a list."""
    top, nodes = _list_at(stack, column, lineno, nodes)
    top[3] = True
    top[6] = column + 2
    top[7] = lineno
    return nodes


def _open(stack: list[list[Any]], top: list[Any], column: int, is_map: bool, lineno: int) -> list[Any]:
    """A new block collection at ``column``: the value of the top's open slot, or the document."""
    if not top[3] or len(stack) > MAX_YAML_DEPTH:
        raise _Unusual  # more indented than the line before with nothing to nest into; too deep
    doc = top[8]
    if doc is None:
        mark = _new_mark(Mark, (lineno, column + 1, None))
        container = _new_map(mark) if is_map else _new_seq(mark)
    else:
        mark = NOWHERE
        container = _new_dict(MarkedDict) if is_map else _new_list(MarkedList)
        container._doc = doc
    if top[2] is None:  # the document
        if not is_map:
            raise _Unusual  # a list: the general way says what a tree file cannot be
        top[1] = container
        top[3] = False
    elif doc is not None:  # _fill, inline, lazy: no marks
        top[3] = False
        if top[2]:
            top[1][top[4]] = container
        else:
            _list_append(top[1], container)
    else:
        _fill(top, container, mark)
    frame = [column, container, is_map, False, None, None, 0, 0, doc]
    stack.append(frame)
    return frame


def _fill(frame: list[Any], value: Any, mark: Mark) -> None:
    frame[3] = False
    container = frame[1]
    if frame[8] is not None:  # lazy: no marks
        if frame[2]:
            container[frame[4]] = value
        else:
            _list_append(container, value)
    elif frame[2]:
        key = frame[4]
        container[key] = value
        container.key_marks[key] = frame[5]
        container.value_marks[key] = mark
    else:
        _list_append(container, value)
        container.item_marks.append(mark)


def _close_slot(frame: list[Any], nodes: int) -> int:
    """Fills an open slot with the empty value (null), marked where libyaml marks it: after the ':' or '-'."""
    if frame[2] is None:
        raise _Unusual  # an empty document
    _fill(frame, None, NOWHERE if frame[8] is not None else _new_mark(Mark, (frame[7], frame[6], None)))
    return nodes - 1
