"""Typed fields of node kinds: what a tree file may write under a node, checked at load.

Every node kind (built-in or a plugin registered through the ``bt_ros.leaves`` entry
point) declares its fields as a tuple of :class:`Field`. The loader converts and
checks each value with the field's type, so a typo or a wrong type is an error with
file:line before anything runs, and the JSON Schema for editors is generated from
the same declarations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from bt_ros.expressions import ExpressionError, compile_expression
from bt_ros.status import RESULTS, parse_status
from bt_ros.templates import compile_template, compile_value


class FieldError(ValueError):
    """A value that does not fit its field. ``column`` is an offset into a string value."""

    def __init__(self, message: str, column: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.column = column


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class FieldType:
    """How to convert a YAML value, and its JSON Schema."""

    name: str
    convert: Callable[[Any], Any]
    schema: dict[str, Any]


def _string(value: Any) -> str:
    if not isinstance(value, str):
        raise FieldError(f"expected a string, got {_describe(value)}")
    return value


def _number(value: Any) -> float:
    if not _is_number(value):
        raise FieldError(f"expected a number, got {_describe(value)}")
    try:  # an int with 400 digits does not fit a float
        number = float(value)
    except OverflowError:
        raise FieldError("number too large") from None
    if not math.isfinite(number):
        raise FieldError(f"expected a number, got {_describe(value)}")
    return number


#: Whole-number fields (counts, retries, sizes) are bounded like a signed 64-bit integer.
_INT_LIMIT = 2**63


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FieldError(f"expected a whole number, got {_describe(value)}")
    if not -_INT_LIMIT <= value < _INT_LIMIT:
        raise FieldError("number too large")
    return value


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise FieldError(f"expected true or false, got {_describe(value)}")
    return value


def _expression(value: Any) -> Any:
    if isinstance(value, bool):
        value = "true" if value else "false"
    elif _is_number(value):
        value = repr(value)
    if not isinstance(value, str):
        raise FieldError(f"expected an expression (a string), got {_describe(value)}")
    try:
        return compile_expression(value)
    except ExpressionError as exc:
        raise FieldError(str(exc), exc.column) from None


def _template(value: Any) -> Any:
    if _is_number(value) or isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str):
        raise FieldError(f"expected a string, got {_describe(value)}")
    try:
        return compile_template(value)
    except ExpressionError as exc:
        raise FieldError(str(exc), exc.column) from None


def _value(value: Any) -> Any:
    try:
        return compile_value(value)
    except ExpressionError as exc:
        raise FieldError(str(exc)) from None


#: The usual spellings of the results, found without parse_status's case folding.
_RESULT_SPELLINGS = {**{s.name: s for s in RESULTS}, **{s.name.lower(): s for s in RESULTS}}


def _status(value: Any) -> Any:
    if value.__class__ is str:
        status = _RESULT_SPELLINGS.get(value)
        if status is not None:
            return status
    try:
        return parse_status(value, RESULTS)
    except ValueError as exc:
        raise FieldError(str(exc)) from None


def _status_list(value: Any) -> list[Any]:
    if not isinstance(value, list):
        raise FieldError(f"expected a list of statuses, got {_describe(value)}")
    return [_status(v) for v in value]


def _mapping(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise FieldError(f"expected a mapping, got {_describe(value)}")
    return dict(value)


def _assignments(value: Any) -> dict[str, Any]:
    """``{key: expression-or-literal}``: strings are expressions, other values literals."""
    if not isinstance(value, dict) or not value:
        raise FieldError(f"expected a non-empty mapping of key: value, got {_describe(value)}")
    out: dict[str, Any] = {}
    for key, item in value.items():
        check_key(key)
        if isinstance(item, str):
            try:
                out[key] = compile_expression(item)
            except ExpressionError as exc:
                raise FieldError(f"value of {key!r}: {exc}") from None
        else:
            out[key] = item
    return out


def _any(value: Any) -> Any:
    return value


def check_key(key: Any) -> str:
    """Blackboard keys are identifiers, so expressions can name them."""
    if not isinstance(key, str) or not key.isidentifier() or key.startswith("_"):
        raise FieldError(
            f"{key!r} is not a valid blackboard key (letters, digits and _, "
            "not starting with a digit or _)"
        )
    return key


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    kinds = ((bool, "a boolean"), ((int, float), "a number"), (str, "a string"), (list, "a list"), (dict, "a mapping"))
    kind = next((name for types, name in kinds if isinstance(value, types)), type(value).__name__)
    text = repr(value)
    return f"{kind} ({text if len(text) < 40 else text[:37] + '...'})"


STRING = FieldType("string", _string, {"type": "string"})
NUMBER = FieldType("number", _number, {"type": "number"})
INTEGER = FieldType("integer", _integer, {"type": "integer"})
BOOLEAN = FieldType("boolean", _boolean, {"type": "boolean"})
EXPRESSION = FieldType(
    "expression", _expression, {"type": ["string", "boolean", "number"], "description": "expression"}
)
TEMPLATE = FieldType("template", _template, {"type": ["string", "number", "boolean"]})
VALUE = FieldType("value", _value, {})
STATUS = FieldType(
    "status", _status, {"type": "string", "enum": ["RUNNING", "SUCCESS", "FAILURE"]}
)
STATUS_LIST = FieldType(
    "status list",
    _status_list,
    {"type": "array", "items": {"type": "string", "enum": ["RUNNING", "SUCCESS", "FAILURE"]}},
)
MAPPING = FieldType("mapping", _mapping, {"type": "object"})
ASSIGNMENTS = FieldType(
    "assignments",
    _assignments,
    {"type": "object", "propertyNames": {"pattern": "^[A-Za-z][A-Za-z0-9_]*$"}, "minProperties": 1},
)
ANY = FieldType("any", _any, {})


@dataclass(frozen=True)
class Field:
    """One field of a node kind."""

    name: str
    type: FieldType
    doc: str = ""
    required: bool = False
    default: Any = None
    minimum: float | None = None
    #: Extra values accepted below ``minimum`` (e.g. -1 for "forever").
    special: tuple[Any, ...] = ()
    choices: tuple[Any, ...] = ()
    #: The Python keyword the value is passed as (defaults to ``name``).
    argument: str | None = None
    extra_schema: dict[str, Any] = field(default_factory=dict)

    def convert(self, raw: Any) -> Any:
        value = self.type.convert(raw)
        if value in self.special and _is_number(value):
            return value
        if self.minimum is not None and _is_number(value) and value < self.minimum:
            extra = "".join(f" or {s}" for s in self.special)
            raise FieldError(f"must be at least {self.minimum:g}{extra}, got {value:g}")
        if self.choices and value not in self.choices:
            raise FieldError(
                f"{value!r} is not one of " + ", ".join(repr(c) for c in self.choices)
            )
        return value

    def json_schema(self) -> dict[str, Any]:
        schema = dict(self.type.schema)
        if self.doc:
            schema["description"] = self.doc
        if self.minimum is not None and not self.special:
            schema["minimum"] = self.minimum
        if self.choices:
            schema["enum"] = list(self.choices)
        if self.default is not None:
            schema["default"] = self.default
        schema.update(self.extra_schema)
        return schema


# Shared field declarations ---------------------------------------------------------
NAME = Field("name", STRING, "Name of the node in status paths (default: kind + index).")
SECONDS = Field("seconds", NUMBER, "Duration in seconds (ROS time in the executor).", required=True, minimum=0)
