"""``${expr}`` substitution in message fields and log text from tree files.

``"${battery}"`` alone keeps the value's type (a float stays a float, so it can fill a
message field); text around substitutions makes the result a str. ``$${`` is a literal
``${``. Templates are compiled once at load time, like expressions.
"""
from __future__ import annotations

import reprlib
from collections.abc import Callable, Mapping
from typing import Any

from bt_ros.expressions import EvaluationError, Expression, ExpressionError, compile_expression

__all__ = [
    "CompiledValue",
    "EvaluationError",
    "ExpressionError",
    "Template",
    "compile_template",
    "compile_value",
]

MAX_VALUE_DEPTH = 100  # also stops YAML alias cycles
MAX_VALUE_ITEMS = 100_000  # also stops "billion laughs" alias expansion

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
        only_one = len(parts) == 1 and isinstance(parts[0], Expression)
        self._single = parts[0] if only_one else None

    def render(self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None) -> Any:
        """The value itself for a lone ``${expr}``; otherwise the substituted str."""
        if self._single is not None:
            return self._single.evaluate(env, local)
        return "".join([
            part if isinstance(part, str) else _as_text(part, env, local)
            for part in self._parts
        ])

    def __repr__(self) -> str:
        return f"Template({self.text!r})"


def _as_text(
    expression: Expression, env: Mapping[str, Any], local: Mapping[str, Any] | None
) -> str:
    value = expression.evaluate(env, local)
    try:
        return str(value)
    except Exception as exc:  # e.g. an int over Python's 4300-digit str() limit
        raise EvaluationError(
            f"value cannot be shown as text ({type(exc).__name__}: {exc})", expression.source
        ) from exc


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
