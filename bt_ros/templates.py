"""``${expr}`` substitution in message fields and log text from tree files.

``"${battery}"`` alone keeps the value's type (a float stays a float, so it can fill a
message field); text around substitutions makes the result a str. ``$${`` is a literal
``${``. Templates are compiled once at load time, like expressions.
"""
from __future__ import annotations

import collections
import reprlib
from collections.abc import Callable, Mapping
from typing import Any

from bt_ros.bounds import MAX_NESTING, MAX_TEXT_LENGTH, expanded_items, text_problem
from bt_ros.expressions import EvaluationError, Expression, ExpressionError, compile_expression

__all__ = [
    "CompiledValue",
    "EvaluationError",
    "ExpressionError",
    "Template",
    "compile_template",
    "compile_value",
    "shown",
]

MAX_VALUE_DEPTH = 100  # also stops YAML alias cycles
MAX_VALUE_ITEMS = 100_000  # also stops "billion laughs" alias expansion
MAX_LOG_LENGTH = 10_000  # characters of one ``log`` message; the rest is cut
_DIRECT_ITEMS = 10_000  # up to this many nested items str() is used as it is

_Renderer = Callable[[Mapping[str, Any], Mapping[str, Any] | None], Any]


class Template:
    """Text with ``${expr}`` substitutions."""

    __slots__ = ("text", "names", "is_constant", "_parts", "_single")

    def __init__(self, text: str, parts: list[str | Expression]) -> None:
        self.text = text
        self._parts = tuple(parts)
        expressions = [part for part in parts if isinstance(part, Expression)]
        self.names: frozenset[str] = frozenset().union(*(e.names for e in expressions))
        self.is_constant = not self.names
        first = parts[0] if len(parts) == 1 else None
        self._single: Expression | None = first if isinstance(first, Expression) else None

    def render(self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None) -> Any:
        """The value itself for a lone ``${expr}``; otherwise the substituted str
        (at most MAX_TEXT_LENGTH characters, see :func:`shown`)."""
        if self._single is not None:
            return self._single.evaluate(env, local)
        return self.render_text(env, local)

    def render_text(
        self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None,
        limit: int = MAX_TEXT_LENGTH,
    ) -> str:
        """Always text, and at most ``limit`` characters plus a note saying it was cut."""
        texts: list[str] = []
        total: int | None = 0
        for part in self._parts:
            length: int | None
            if isinstance(part, str):
                text, length = part, len(part)
            else:
                text, length = _as_text(part, env, local, limit)
            texts.append(text)
            total = None if total is None or length is None else total + length
        return _cut("".join(texts), limit, total)

    def __repr__(self) -> str:
        return f"Template({self.text!r})"


def _as_text(
    expression: Expression, env: Mapping[str, Any], local: Mapping[str, Any] | None, limit: int
) -> tuple[str, int | None]:
    value = expression.evaluate(env, local)
    try:
        return _text(value, limit)
    except Exception as exc:  # e.g. an int over Python's 4300-digit str() limit
        raise EvaluationError(
            f"value cannot be shown as text ({type(exc).__name__}: {exc})", expression.source
        ) from exc


def _cut(text: str, limit: int, total: int | None) -> str:
    """``text`` (``total`` characters in full, None: unknown but more) cut to ``limit``."""
    if total is not None and total <= limit:
        return text
    of = f"more than {limit:,}" if total is None else f"{total:,}"
    return f"{text[:limit]}… [cut at {limit:,} of {of} characters]"


class _Full(Exception):
    """The text being written has reached its limit."""


_BRACKETS: dict[type, tuple[str, str]] = {
    list: ("[", "]"), tuple: ("(", ")"), dict: ("{", "}"), set: ("{", "}"),
    frozenset: ("frozenset({", "})"), collections.deque: ("deque([", "])"),
}
_EMPTY = {set: "set()", frozenset: "frozenset()"}


class _Writer:
    """Writes what ``str()`` would, stopping after ``room`` characters, so showing a
    value that expands to 2**40 items costs ``room`` steps, not 2**40."""

    def __init__(self, room: int) -> None:
        self.room = room
        self.pieces: list[str] = []

    def add(self, text: str) -> None:
        self.pieces.append(text[:self.room])
        self.room -= len(text)
        if self.room <= 0:
            raise _Full

    def write(self, value: Any, depth: int) -> None:
        brackets = _BRACKETS.get(value.__class__)
        if brackets is None:
            self.add(repr(value))
            return
        if not value and value.__class__ in _EMPTY:
            self.add(_EMPTY[value.__class__])
            return
        if depth >= MAX_NESTING:
            self.add(brackets[0] + "..." + brackets[1])
            return
        self.add(brackets[0])
        pairs = value.items() if value.__class__ is dict else None
        for index, item in enumerate(pairs if pairs is not None else value):
            if index:
                self.add(", ")
            if pairs is not None:
                self.write(item[0], depth + 1)
                self.add(": ")
                self.write(item[1], depth + 1)
            else:
                self.write(item, depth + 1)
        if value.__class__ is tuple and len(value) == 1:
            self.add(",")
        self.add(brackets[1])


def _text(value: Any, limit: int) -> tuple[str, int | None]:
    """``str(value)``, or its first ``limit`` characters or more, and its full length
    (None when unknown: it was not worth computing)."""
    if value.__class__ is not str:
        if value.__class__ in _BRACKETS and expanded_items(value, _DIRECT_ITEMS) is None:
            writer = _Writer(limit + 1)
            try:
                writer.write(value, 0)
            except _Full:
                return "".join(writer.pieces), None
            value = "".join(writer.pieces)
        else:
            value = str(value)
    return value[:limit + 1], len(value)


def shown(value: Any, limit: int = MAX_TEXT_LENGTH) -> str:
    """``str(value)`` cut to ``limit`` characters (saying so), in at most about
    ``limit`` steps even for a value whose parts are shared many times over."""
    text, total = _text(value, limit)
    return _cut(text, limit, total)


def _closing_brace(text: str, start: int) -> int | None:
    """Index of the ``}`` ending an expression, skipping nested braces and quotes."""
    depth = 0
    quote = ""
    index = start
    while index < len(text):
        char = text[index]
        if quote:
            if char == "\\":
                index += 1
            elif char == quote:
                quote = ""
        elif char in "'\"":
            quote = char
        elif char == "{":
            depth += 1
        elif char == "}":
            if depth == 0:
                return index
            depth -= 1
        index += 1
    return None


def _compile_part(text: str, offset: int, source: str) -> Expression:
    """Compile one ``${...}`` body, reporting errors against the whole text."""
    try:
        return compile_expression(source)
    except ExpressionError as exc:
        column = offset - 2 if exc.column is None else offset + exc.column
        raise ExpressionError(exc.message, text, column) from exc


def compile_template(text: str) -> Template:
    """Split ``text`` at ``${...}`` and compile each part; raises only ExpressionError."""
    if not isinstance(text, str):
        raise ExpressionError(
            f"a template must be a string, not {type(text).__name__}", repr(text)
        )
    problem = text_problem(text)
    if problem is not None:
        column = next(i for i, char in enumerate(text) if text_problem(char))
        raise ExpressionError(f"text {problem}", text, column)
    parts: list[str | Expression] = []
    pending = ""  # literal text not yet in parts
    position = 0
    while (start := text.find("${", position)) >= 0:
        if start > position and text[start - 1] == "$":  # "$${" is a literal "${"
            pending += text[position:start - 1] + "${"
            position = start + 2
            continue
        end = _closing_brace(text, start + 2)
        if end is None:
            raise ExpressionError("unterminated '${' (no matching '}')", text, start)
        pending += text[position:start]
        if pending:
            parts.append(pending)
            pending = ""
        parts.append(_compile_part(text, start + 2, text[start + 2:end]))
        position = end + 1
    pending += text[position:]
    if pending or not parts:
        parts.append(pending)
    return Template(text, parts)


class CompiledValue:
    """A YAML value (nested dicts/lists/tuples) whose strings may hold templates.

    Only values are templated; dict keys are kept as they are.
    """

    __slots__ = ("is_constant", "names", "_render")

    def __init__(self, render: _Renderer, names: frozenset[str]) -> None:
        self.is_constant = not names
        self.names = names
        self._render = render

    def render(self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None) -> Any:
        """Fresh containers for parts that read names; constant parts are shared."""
        return self._render(env, local)


def _constant(value: Any) -> _Renderer:
    def render_constant(env: Mapping[str, Any], local: Mapping[str, Any] | None) -> Any:
        return value
    return render_constant


class _ValueCompiler:
    """Walks one YAML value; every node is either fixed (a value) or a renderer."""

    def __init__(self, root: Any) -> None:
        self.root = root
        self.items = 0
        self.texts: dict[str, tuple[bool, Any, frozenset[str]]] = {}  # YAML repeats a lot

    def error(self, message: str) -> ExpressionError:
        return ExpressionError(message, reprlib.repr(self.root))

    def compile(self, value: Any, depth: int) -> tuple[bool, Any, frozenset[str]]:
        """Return ``(fixed, value_or_renderer, names)``."""
        self.items += 1
        if self.items > MAX_VALUE_ITEMS:
            raise self.error(f"value has more than {MAX_VALUE_ITEMS} items")
        if depth > MAX_VALUE_DEPTH:
            raise self.error(
                f"value is nested deeper than {MAX_VALUE_DEPTH} levels (or contains a cycle)"
            )
        if isinstance(value, str):
            if value not in self.texts:
                self.texts[value] = self.compile_text(value)
            return self.texts[value]
        if isinstance(value, dict):
            keys = list(value)
            for key in keys:
                problem = text_problem(key) if isinstance(key, str) else None
                if problem is not None:
                    raise self.error(f"key {key!r} {problem}")
            return self.compile_items(
                [value[key] for key in keys], depth, lambda items: dict(zip(keys, items))
            )
        if isinstance(value, list):
            return self.compile_items(value, depth, list)
        if isinstance(value, tuple):
            return self.compile_items(list(value), depth, tuple)
        return True, value, frozenset()

    def compile_text(self, text: str) -> tuple[bool, Any, frozenset[str]]:
        if "${" not in text:
            problem = text_problem(text)
            if problem is not None:  # it would fail when the message is published
                raise self.error(f"text {text!r} {problem}")
            return True, text, frozenset()
        template = compile_template(text)
        if template.is_constant:
            try:  # "$${x}" or "${1 + 2}": render once now
                return True, template.render({}), frozenset()
            except EvaluationError:  # e.g. "${1/0}": fail when rendered, like expressions
                pass
        return False, template.render, template.names

    def compile_items(
        self, items: list[Any], depth: int, build: Callable[[list[Any]], Any]
    ) -> tuple[bool, Any, frozenset[str]]:
        compiled = [self.compile(item, depth + 1) for item in items]
        names = frozenset().union(*(item_names for _, _, item_names in compiled))
        if all(fixed for fixed, _, _ in compiled):
            return True, build([item for _, item, _ in compiled]), names
        renderers = [item if not fixed else _constant(item) for fixed, item, _ in compiled]

        def render_items(env: Mapping[str, Any], local: Mapping[str, Any] | None) -> Any:
            return build([render(env, local) for render in renderers])
        return False, render_items, names


def compile_value(value: Any) -> CompiledValue:
    """Compile a YAML value once; raises only ExpressionError."""
    fixed, item, names = _ValueCompiler(value).compile(value, 0)
    return CompiledValue(_constant(item) if fixed else item, names)
