"""Size limits for the values expressions build and the blackboard holds.

A tree can feed a value back into itself on every tick (``set: {s: "s + s"}`` under a
``repeat``), so without a bound a valid tree doubles a string until the process runs
out of memory, or nests ``[w, w]`` until printing or comparing it takes 2**40 steps.
Every such value is measured here, cheaply: shared parts are counted once per use
(as ``str()`` or ``==`` would walk them) but visited once, and the walk stops as
soon as a limit is crossed, so measuring costs at most the limit, never the
expanded size. The limits are far above what a real tree holds.
"""
from __future__ import annotations

import array
import collections
import re
import sys
from typing import Any

__all__ = [
    "MAX_INT_BITS",
    "MAX_ITEMS",
    "MAX_NESTING",
    "MAX_TEXT_LENGTH",
    "ValueRefused",
    "check_value",
    "expanded_items",
    "text_problem",
    "value_problem",
]

MAX_TEXT_LENGTH = 1_000_000  # characters in one value (all its strings together)
MAX_ITEMS = 100_000  # elements of a value's containers, nested ones included
MAX_NESTING = 100  # levels of containers inside containers
MAX_INT_BITS = 4096  # an integer's size (Python's str() refuses ~14,000 bits anyway)

_SURROGATE = re.compile("[\ud800-\udfff]")
_SCALARS = frozenset({bool, float, complex, type(None)})
_CONTAINERS = frozenset({list, tuple, set, frozenset, dict, collections.deque})
_FLAT_TEXT = frozenset({bytes, bytearray})


class ValueRefused(ValueError):
    """A value over a limit, or text that cannot be encoded (a lone surrogate)."""

    def __init__(self, problem: str) -> None:
        super().__init__(problem)
        self.problem = problem  # reads after "value of 'key' ..." or "result ..."


class _Over(Exception):
    """Unwinds the walk the moment a limit is crossed."""

    def __init__(self, problem: str) -> None:
        super().__init__(problem)
        self.problem = problem


def encodable(text: str) -> str:
    """``text`` with any lone surrogate as a backslash escape, so every UTF-8 publisher
    and logger takes it (the one fix for text that got past the load-time refusals)."""
    if text_problem(text) is None:
        return text
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def text_problem(text: str) -> str | None:
    """Why ``text`` cannot be published or logged: only a lone surrogate (U+D800..U+DFFF)
    makes UTF-8 encoding fail, and only escapes (``'\\ud800'``) produce one."""
    if text.isascii():  # O(1) in CPython
        return None
    found = _SURROGATE.search(text)
    if found is None:
        return None
    return (
        f"holds a lone surrogate (U+{ord(found.group()):04X}) at character {found.start() + 1}, "
        "which cannot be encoded as UTF-8"
    )


def _int_problem(value: int) -> str | None:
    bits = value.bit_length()
    if bits > MAX_INT_BITS:
        return f"would be an integer of {bits:,} bits; the limit is {MAX_INT_BITS:,}"
    return None


# Sizes of recently measured big containers, so re-writing or re-reading the same
# object (``set: {p: "path"}`` every tick, ``[w, w]`` over a stored ``w``) costs O(1).
# An entry holds its object (so its id cannot be reused) and is trusted only while
# the length is unchanged: expressions never mutate values; a plugin that mutates one
# in place has bypassed the blackboard anyway. Few entries, so little is kept alive.
_KNOWN: dict[int, tuple[Any, int, int, int, bool]] = {}
_KNOWN_ENTRIES = 16
_KNOWN_FROM = 64  # containers shorter than this are measured again: it is cheap
_WALKED = _CONTAINERS | _FLAT_TEXT | {array.array}  # types whose parts count


def _remember(value: Any, length: int, items: int, chars: int, strict: bool) -> None:
    if len(_KNOWN) >= _KNOWN_ENTRIES:
        try:  # another thread (a load) may measure at the same time: losing an entry is fine
            del _KNOWN[next(iter(_KNOWN))]
        except (KeyError, RuntimeError, StopIteration):
            pass
    _KNOWN[id(value)] = (value, length, items, chars, strict)


class _Walk:
    """One measurement: expanded ``items`` and ``chars`` per container, memoised by id
    (the objects stay alive during the walk, so ids are stable)."""

    __slots__ = ("memo", "strict", "item_limit", "char_limit")

    def __init__(self, strict: bool, item_limit: int, char_limit: int) -> None:
        self.memo: dict[int, tuple[int, int]] = {}
        self.strict = strict  # also refuse lone surrogates and huge ints
        self.item_limit = item_limit
        self.char_limit = char_limit

    def scalar(self, value: Any) -> tuple[int, int]:
        """Size of a non-container: text counts its characters, arrays their elements."""
        cls = value.__class__
        if cls is str:
            if self.strict:
                problem = text_problem(value)
                if problem is not None:
                    raise _Over(problem)
            return 0, len(value)
        if cls is int:
            if self.strict:
                problem = _int_problem(value)
                if problem is not None:
                    raise _Over(problem)
            return 0, 0
        if cls in _FLAT_TEXT:
            return 0, len(value)
        if cls is array.array:
            return len(value), 0
        if cls.__name__ == "ndarray":  # numpy, from fixed-size message fields
            return int(getattr(value, "size", 0)), 0
        return 0, 0  # a number, None, or an opaque object such as a ROS message

    def flat(self, parts: Any, kinds: set[type]) -> int:
        """Characters in a container of numbers, strings and opaque objects, refusing
        what strict refuses; C-speed passes instead of a Python loop per part."""
        chars = 0
        if str in kinds:
            texts = [part for part in parts if part.__class__ is str]
            chars = sum(map(len, texts))
            if self.strict and not all(map(str.isascii, texts)):
                for text in texts:
                    problem = text_problem(text)
                    if problem is not None:
                        raise _Over(problem)
        if int in kinds and self.strict:
            widest = max((part for part in parts if part.__class__ is int), key=int.bit_length)
            problem = _int_problem(widest)
            if problem is not None:
                raise _Over(problem)
        return chars

    def size(self, value: Any, depth: int) -> tuple[int, int]:
        cls = value.__class__
        if cls not in _CONTAINERS:
            return self.scalar(value)
        key = id(value)
        known = self.memo.get(key)
        if known is not None:
            return known
        length = len(value)
        if length >= _KNOWN_FROM:
            entry = _KNOWN.get(key)
            if (entry is not None and entry[0] is value and entry[1] == length
                    and (entry[4] or not self.strict)):
                known = self.memo[key] = entry[2], entry[3]
                return known  # the caller compares with its limits
        if depth >= MAX_NESTING:  # also ends a walk round a reference cycle
            raise _Over(f"would be nested deeper than {MAX_NESTING:,} levels (or contains itself)")
        parts = (*value.keys(), *value.values()) if cls is dict else value
        items = len(parts)
        limit, char_limit, strict = self.item_limit, self.char_limit, self.strict
        if items > limit:
            raise _Over(f"would hold {items:,} items; the limit is {limit:,}")
        kinds = set(map(type, parts))
        if kinds.isdisjoint(_WALKED) and not any(kind.__name__ == "ndarray" for kind in kinds):
            chars = self.flat(parts, kinds)
        else:
            chars = 0
            for part in parts:
                part_cls = part.__class__
                if part_cls in _SCALARS:
                    continue
                if part_cls is int:
                    if strict and part.bit_length() > MAX_INT_BITS:
                        raise _Over(_int_problem(part) or "")
                    continue
                if part_cls is str and not strict:
                    chars += len(part)
                else:
                    more, more_chars = self.size(part, depth + 1)
                    items += more
                    chars += more_chars
                    if items > limit:
                        raise _Over(
                            f"would hold at least {items:,} items (a part used twice counts "
                            f"twice); the limit is {limit:,}"
                        )
                if chars > char_limit:
                    break
        if chars > char_limit:
            raise _Over(
                f"would hold at least {chars:,} characters of text; the limit is {char_limit:,}"
            )
        self.memo[key] = (items, chars)
        if length >= _KNOWN_FROM:
            _remember(value, length, items, chars, strict)
        return items, chars


def value_problem(value: Any) -> str | None:
    """Why ``value`` may not be kept (on the blackboard), or None when it may.

    Text over MAX_TEXT_LENGTH characters, containers over MAX_ITEMS elements or
    MAX_NESTING levels, integers over MAX_INT_BITS, and lone surrogates are refused.
    """
    cls = value.__class__
    if cls in _SCALARS:
        return None
    if cls is int:
        return _int_problem(value)
    if cls is str:
        if len(value) > MAX_TEXT_LENGTH:
            return f"would be {len(value):,} characters; the limit is {MAX_TEXT_LENGTH:,}"
        return text_problem(value)
    if (cls is list or cls is tuple) and len(value) <= 16:
        # a short list of plain scalars and ASCII text (most displays): no walk
        chars = 0
        for part in value:
            part_cls = part.__class__
            if part_cls in _SCALARS:
                continue
            if part_cls is str and part.isascii():
                chars += len(part)
            elif part_cls is not int or part.bit_length() > MAX_INT_BITS:
                break
        else:
            if chars <= MAX_TEXT_LENGTH:
                return None
    entry = _KNOWN.get(id(value))
    if entry is not None and entry[0] is value and entry[1] == len(value) and entry[4]:
        return None  # measured (strictly, within the limits) when it was first written
    try:
        items, chars = _Walk(True, MAX_ITEMS, MAX_TEXT_LENGTH).size(value, 0)
    except _Over as over:
        return over.problem
    if items > MAX_ITEMS:
        return f"would hold {items:,} items; the limit is {MAX_ITEMS:,}"
    if chars > MAX_TEXT_LENGTH:
        return f"would be {chars:,} characters; the limit is {MAX_TEXT_LENGTH:,}"
    return None


def check_value(value: Any) -> None:
    """Raise :class:`ValueRefused` when :func:`value_problem` finds one."""
    problem = value_problem(value)
    if problem is not None:
        raise ValueRefused(problem)


def expanded_items(value: Any, limit: int = MAX_ITEMS) -> int | None:
    """Container elements ``==``, ``<`` or ``hash()`` would visit in ``value`` (a part
    used twice counts twice), or None when more than ``limit``; costs at most about
    ``limit`` steps. Text is not counted: comparing it is one C loop."""
    cls = value.__class__
    if cls not in _CONTAINERS:
        return 0
    if (cls is list or cls is tuple) and len(value) <= 16:
        for part in value:
            if part.__class__ in _CONTAINERS:
                break
        else:
            return len(value)
    try:
        items, _ = _Walk(False, limit, sys.maxsize).size(value, 0)
    except _Over:
        return None
    return items if items <= limit else None
