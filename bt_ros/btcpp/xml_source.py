"""Reads BehaviorTree.CPP XML as untrusted input, remembering where everything is.

The standard library's expat parser (:mod:`xml.parsers.expat`) does the parsing; it
is configured to refuse what makes XML dangerous rather than to tolerate it: a
DOCTYPE (and so every internal or external DTD), entity declarations (billion laughs,
quadratic blow-up), external entities and parameter entities are errors the moment
expat sees them, and an undefined entity reference (``&foo;``) is expat's own error.
defusedxml would do the same on top of the same expat; the stdlib keeps bt_ros free of
another dependency, and the handlers below give the positions we need anyway.

Bounded: the text is at most ``yaml_source.MAX_BYTES`` (read through
``tree_files.read_text``), at most :data:`MAX_ELEMENTS` elements nested at most
:data:`MAX_DEPTH` deep, at most :data:`MAX_ATTRIBUTES` attributes per element, and
the clock is checked while parsing. Every element and every attribute (its name and
its value) keeps a 1-based (line, column) :class:`~bt_ros.yaml_source.Mark`; error
messages are expat's (a fixed text per error code) and never quote the file.
"""
from __future__ import annotations

import bisect
import re
import time
from xml.parsers import expat

from bt_ros.yaml_source import MAX_BYTES, Mark

MAX_ELEMENTS = 100_000
MAX_DEPTH = 200
MAX_ATTRIBUTES = 200
_CLOCK_EVERY = 256
#: One attribute inside a start tag: name, '=', quoted value (expat has checked the syntax).
_ATTRIBUTE = re.compile(rb"""([^\s=/>]+)\s*=\s*(?:"([^"]*)"|'([^']*)')""")
#: What ends a stretch of a start tag outside quotes: its '>' or an opening quote.
_TAG_STOP = re.compile(rb"""[>"']""")


class XmlProblem(Exception):
    """The text is not XML we accept; carries the position."""

    def __init__(self, message: str, mark: Mark) -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark


class Element:
    """One XML element: its tag, attributes (in file order) and where each one is."""

    __slots__ = ("tag", "attrs", "mark", "name_marks", "value_marks", "raw_values", "children", "has_text")

    def __init__(self, tag: str, attrs: dict[str, str], mark: Mark) -> None:
        self.tag, self.attrs, self.mark = tag, attrs, mark  # mark: the '<' of the start tag
        self.name_marks: dict[str, Mark] = {}  # each attribute's name
        self.value_marks: dict[str, Mark] = {}  # each value's opening quote (style '"')
        self.raw_values: dict[str, str] = {}  # values as written, where that differs (entities, line breaks)
        self.children: list[Element] = []
        self.has_text = False  # non-blank character data directly inside

    def name_mark(self, attr: str) -> Mark:
        return self.name_marks.get(attr, self.mark)

    def value_mark(self, attr: str) -> Mark:
        return self.value_marks.get(attr, self.name_mark(attr))

    def inside(self, attr: str, offset: int) -> Mark:
        """The position of character ``offset`` of the attribute's (decoded) value in the file."""
        mark = self.value_mark(attr)
        raw = self.raw_values.get(attr)
        if raw is None:
            return Mark(mark.line, mark.column + 1 + offset, mark.style)
        j = 0
        for _ in range(offset):  # one decoded character: an entity (&amp;) or one written character
            if j >= len(raw):
                break
            end = raw.find(";", j) if raw[j] == "&" else -1
            j = end + 1 if end >= 0 else j + 1
        before = raw[:j]
        if "\n" not in before:
            return Mark(mark.line, mark.column + 1 + j, mark.style)
        return Mark(mark.line + before.count("\n"), len(before) - before.rfind("\n"), mark.style)


class _Positions:
    """Byte offsets of the UTF-8 text -> 1-based line and character column."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.starts = [0]
        find = data.find
        at = find(b"\n")
        while at >= 0:
            self.starts.append(at + 1)
            at = find(b"\n", at + 1)

        self._last = (-1, 0, 0)  # (line, byte offset, column) of the last mark: marks mostly move forward

    def mark(self, offset: int, style: str | None = None) -> Mark:
        line = bisect.bisect_right(self.starts, offset) - 1
        last_line, last_offset, last_column = self._last
        if line == last_line and offset >= last_offset:  # count only the characters since then
            column = last_column + len(self.data[last_offset:offset].decode("utf-8", "replace"))
        else:
            column = len(self.data[self.starts[line]:offset].decode("utf-8", "replace")) + 1
        self._last = (line, offset, column)
        return Mark(line + 1, column, style)


def _refuse(message: str) -> XmlProblem:
    return XmlProblem(message, Mark(0, 0))


def parse(text: str, deadline: float | None = None) -> Element:
    """The root element of ``text``; XmlProblem (positioned) for anything refused."""
    if len(text) > MAX_BYTES:
        raise XmlProblem(f"file is larger than {MAX_BYTES // (1024 * 1024)} MiB", Mark(1, 1))
    try:
        data = text.encode("utf-8")
    except UnicodeEncodeError as exc:
        before = text[:exc.start]
        raise XmlProblem("a character that is not valid Unicode (a lone surrogate)",
                         Mark(before.count("\n") + 1, exc.start - (before.rfind("\n") + 1) + 1)) from None
    nul = text.find("\0")
    if nul >= 0:  # UTF-16 read as UTF-8 looks like this; expat would even guess UTF-16, with wrong columns
        before = text[:nul]
        raise XmlProblem("a NUL character (tree files are UTF-8 text; UTF-16 files must be converted)",
                         Mark(before.count("\n") + 1, nul - (before.rfind("\n") + 1) + 1))
    positions = _Positions(data)
    parser = expat.ParserCreate(encoding="utf-8")  # the text is UTF-8 whatever the declaration says
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.buffer_text = True
    stack: list[Element] = []
    top: list[Element] = []
    count = [0, 0]  # elements, and work since the clock was last read (an element plus its attributes)

    def here() -> Mark:
        return positions.mark(parser.CurrentByteIndex)

    def doctype(*_args: object) -> None:
        raise XmlProblem("a DOCTYPE is not allowed in tree files (no DTDs, no entities)", here())

    def entity(*_args: object) -> None:
        raise XmlProblem("entity declarations are not allowed in tree files", here())

    def external(*_args: object) -> int:
        raise XmlProblem("external entities are not allowed in tree files", here())

    def start(tag: str, attrs: dict[str, str]) -> None:
        offset = parser.CurrentByteIndex
        count[0] += 1
        if count[0] > MAX_ELEMENTS:
            raise XmlProblem(f"the file has more than {MAX_ELEMENTS} elements", positions.mark(offset))
        if len(stack) >= MAX_DEPTH:
            raise XmlProblem(f"elements nested deeper than {MAX_DEPTH} levels", positions.mark(offset))
        if len(attrs) > MAX_ATTRIBUTES:
            raise XmlProblem(f"an element with more than {MAX_ATTRIBUTES} attributes", positions.mark(offset))
        count[1] += 1 + len(attrs)  # each attribute costs about what an element does (its marks)
        if count[1] >= _CLOCK_EVERY:
            count[1] = 0
            if deadline is not None and time.monotonic() > deadline:
                raise XmlProblem("reading the XML took too long", positions.mark(offset))
        element = Element(tag, attrs, positions.mark(offset))
        if attrs:
            _attribute_marks(element, data, offset + 1 + len(tag.encode("utf-8")), positions)
        if stack:
            stack[-1].children.append(element)
        else:
            top.append(element)
        stack.append(element)

    def end(_tag: str) -> None:
        stack.pop()

    def characters(chars: str) -> None:
        if stack and chars.strip():
            stack[-1].has_text = True

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.UnparsedEntityDeclHandler = entity
    parser.NotationDeclHandler = entity
    parser.ExternalEntityRefHandler = external
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = characters
    try:
        parser.Parse(data, True)
    except XmlProblem:
        raise
    except expat.ExpatError as exc:
        index = parser.ErrorByteIndex
        where = positions.mark(index) if index >= 0 else Mark(exc.lineno, exc.offset + 1)
        raise XmlProblem(f"malformed XML: {expat.ErrorString(exc.code)}", where) from None
    except RecursionError:  # pragma: no cover - the depth bound comes first
        raise XmlProblem("XML nesting is too deep", Mark(1, 1)) from None
    if not top:
        raise XmlProblem("the file has no XML element", Mark(1, 1))
    return top[0]


def _attribute_marks(element: Element, data: bytes, offset: int, positions: _Positions) -> None:
    """Find each attribute's name and value in the start tag (expat gives neither)."""
    wanted = set(element.attrs)
    end = _tag_end(data, offset)
    for match in _ATTRIBUTE.finditer(data, offset, end):
        name = match.group(1).decode("utf-8", "replace")
        if name not in wanted or name in element.name_marks:
            continue
        element.name_marks[name] = positions.mark(match.start(1))
        quote = match.start(2) if match.group(2) is not None else match.start(3)
        element.value_marks[name] = positions.mark(quote - 1, '"')
        raw = match.group(2) if match.group(2) is not None else match.group(3)
        if b"&" in raw or b"\n" in raw or b"\r" in raw or b"\t" in raw:
            element.raw_values[name] = raw.decode("utf-8", "replace")


def _tag_end(data: bytes, offset: int) -> int:
    """The offset of the '>' closing the start tag at ``offset`` (quotes respected).

    Jumps from quote to quote with the C-level searches: a Python loop over every byte
    took seconds for one multi-megabyte attribute, unbounded by the parse's clock."""
    n = len(data)
    i = offset
    while i < n:
        match = _TAG_STOP.search(data, i)
        if match is None:
            return n
        at = match.start()
        if data[at] == 0x3E:
            return at
        close = data.find(data[at:at + 1], at + 1)
        if close < 0:
            return n
        i = close + 1
    return n
