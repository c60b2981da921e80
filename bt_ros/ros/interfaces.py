"""ROS interface types by name, and message values checked and built from YAML data.

Everything here works on the Python classes that ``rosidl_generator_py`` makes for
each message, service and action, through their ``SLOT_TYPES`` (``rosidl_parser``
definitions) and ``get_fields_and_field_types()``. It never imports rclpy: tree files
are checked at load time, before any ROS node exists.

* :func:`import_interface` turns ``"pkg/msg/Type"`` into the class, with "did you
  mean" help taken from the ament index when a name is wrong.
* :func:`check_values` checks a nested dict from a tree file against a message type
  at load time; leaves that are only known at run time (objects whose
  ``is_constant`` is False, like compiled templates) are checked by field name only.
* :func:`build_message` makes the message from the rendered values at run time.

Every problem is an :class:`InterfaceError` whose ``path`` says where inside the
given values it is, e.g. ``("poses", 2, "header")``.
"""
from __future__ import annotations

import array
import importlib
import importlib.util
import math
import numbers
import os
import re
import reprlib
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import rosidl_parser.definition as idl

from bt_ros.suggest import did_you_mean

numpy: Any
try:  # the generated classes store fixed-size numeric arrays as numpy arrays
    import numpy as _numpy

    numpy = _numpy
except ImportError:  # pragma: no cover - numpy comes with every ROS 2 Python install
    numpy = None

__all__ = [
    "FieldInfo",
    "InterfaceError",
    "build_message",
    "check_values",
    "describe_type",
    "fields_of",
    "format_path",
    "import_interface",
]

# --------------------------------------------------------------------------- errors

def format_path(path: tuple[str | int, ...]) -> str:
    """``("poses", 2, "header")`` -> ``"poses[2].header"``."""
    text = ""
    for part in path:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += f".{part}" if text else str(part)
    return text


class InterfaceError(ValueError):
    """A ROS interface name or message value that does not fit.

    ``message`` is the explanation alone; ``path`` is where inside the given values
    the problem is (``()`` for the type name itself); ``str()`` gives both.
    """

    def __init__(self, message: str, path: tuple[str | int, ...] = ()) -> None:
        self.message = message
        self.path = tuple(path)
        super().__init__(f"{format_path(self.path)}: {message}" if self.path else message)

    def __reduce__(self):  # keep both attributes through pickling (multiprocessing)
        return (type(self), (self.message, self.path))


_KIND_WORDS = {"msg": "message", "srv": "service", "action": "action"}
_ARTICLES = {"msg": "a", "srv": "a", "action": "an"}


def _kind_phrase(kind: str) -> str:
    return f"{_ARTICLES[kind]} {_KIND_WORDS[kind]} type"


#: The one did-you-mean rule (bt_ros.suggest).
_did_you_mean = did_you_mean


# --------------------------------------------------------------------------- ament index

def _index_prefixes() -> list[str]:
    prefixes = [sys.prefix]
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry and entry not in prefixes:
            prefixes.append(entry)
    return prefixes


_INDEX_LOCK = threading.Lock()
_INDEX_CACHE: dict[tuple[str, ...], dict[str, str]] = {}


def _interface_index() -> dict[str, str]:
    """Package name -> path of its ``rosidl_interfaces`` index file (first prefix wins)."""
    prefixes = tuple(_index_prefixes())
    with _INDEX_LOCK:
        cached = _INDEX_CACHE.get(prefixes)
        if cached is not None:
            return cached
    found: dict[str, str] = {}
    for prefix in prefixes:
        folder = os.path.join(prefix, "share", "ament_index", "resource_index", "rosidl_interfaces")
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            if not name.startswith(".") and name not in found:
                found[name] = os.path.join(folder, name)
    with _INDEX_LOCK:
        _INDEX_CACHE[prefixes] = found
    return found


def _indexed_types(package: str) -> dict[str, set[str]] | None:
    """``{"msg": {"String", ...}, "srv": {...}, "action": {...}}`` from the index, or None."""
    index_file = _interface_index().get(package)
    if index_file is None:
        return None
    try:
        with open(index_file, encoding="utf-8") as handle:
            lines = handle.read().split()
    except OSError:
        return None
    kinds: dict[str, set[str]] = {"msg": set(), "srv": set(), "action": set()}
    for line in lines:
        folder, _, filename = line.strip().replace("\\", "/").rpartition("/")
        stem, dot, _ext = filename.rpartition(".")
        if folder in kinds and dot and stem:
            kinds[folder].add(stem)
    return kinds


# --------------------------------------------------------------------------- import_interface

_NAME_PART = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_IMPORT_LOCK = threading.Lock()
_IMPORT_CACHE: dict[tuple[str, str, str], type] = {}


def _is_message_class(obj: Any) -> bool:
    return (
        isinstance(obj, type)
        and hasattr(obj, "SLOT_TYPES")
        and callable(getattr(obj, "get_fields_and_field_types", None))
    )


def _fits_kind(obj: Any, kind: str) -> bool:
    if kind == "msg":
        return _is_message_class(obj)
    if kind == "srv":
        return isinstance(obj, type) and all(
            _is_message_class(getattr(obj, part, None)) for part in ("Request", "Response")
        )
    return isinstance(obj, type) and all(
        _is_message_class(getattr(obj, part, None)) for part in ("Goal", "Result", "Feedback")
    )


def _package_exists(package: str) -> bool:
    if package in _interface_index():
        return True
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return False
    if spec is None or not spec.submodule_search_locations:
        return False
    return any(
        os.path.isdir(os.path.join(location, kind))
        for location in spec.submodule_search_locations
        for kind in _KIND_WORDS
    )


def _kind_module(package: str, kind: str) -> Any | None:
    """``package.kind`` imported, or None when the package has no such subpackage."""
    try:
        if importlib.util.find_spec(package) is None:
            return None
        if importlib.util.find_spec(f"{package}.{kind}") is None:
            return None
        return importlib.import_module(f"{package}.{kind}")
    except ModuleNotFoundError:
        return None
    except Exception as exc:  # broken install: missing typesupport library, syntax error...
        raise InterfaceError(
            f"cannot import the {_KIND_WORDS[kind]} types of {package!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from None


def _types_in(package: str, kind: str, module: Any | None) -> set[str]:
    indexed = _indexed_types(package)
    if indexed is not None and indexed[kind]:
        return indexed[kind]
    if module is None:
        return set()
    return {
        name for name in dir(module)
        if not name.startswith("_") and _fits_kind(getattr(module, name, None), kind)
    }


def _other_kind(package: str, type_name: str, kind: str) -> str | None:
    """The other kind (msg/srv/action) that ``package`` has a ``type_name`` of, if any."""
    indexed = _indexed_types(package)
    for other in _KIND_WORDS:
        if other == kind:
            continue
        if indexed is not None:
            if type_name in indexed[other]:
                return other
            continue
        try:
            module = _kind_module(package, other)
        except InterfaceError:
            continue
        if module is not None and _fits_kind(getattr(module, type_name, None), other):
            return other
    return None


def import_interface(name: str, kind: str) -> type:
    """The generated class for ``"pkg/msg/Type"`` (or ``"pkg/Type"``); kind is msg, srv or action.

    Raises only :class:`InterfaceError` (path ``()``), with a suggestion where one fits.
    """
    if kind not in _KIND_WORDS:
        raise InterfaceError(f"interface kind must be 'msg', 'srv' or 'action', not {kind!r}")
    expected = f"expected pkg/{kind}/Type"
    if not isinstance(name, str):
        raise InterfaceError(
            f"{_KIND_WORDS[kind]} type must be a string like 'pkg/{kind}/Type', "
            f"not {type(name).__name__}"
        )
    text = name.strip()
    parts = text.split("/")
    if len(parts) == 2:
        package, type_name = parts
        given_kind = None
    elif len(parts) == 3:
        package, given_kind, type_name = parts
    else:
        raise InterfaceError(f"malformed {_KIND_WORDS[kind]} type name {name!r}: {expected}")
    if not (_NAME_PART.match(package) and _NAME_PART.match(type_name)):
        raise InterfaceError(f"malformed {_KIND_WORDS[kind]} type name {name!r}: {expected}")
    if given_kind is not None and given_kind != kind:
        if given_kind in _KIND_WORDS:
            raise InterfaceError(
                f"{text!r} is {_kind_phrase(given_kind)}, expected {_kind_phrase(kind)} (pkg/{kind}/Type)"
            )
        raise InterfaceError(
            f"malformed {_KIND_WORDS[kind]} type name {name!r}: {expected} "
            f"(the middle part must be msg, srv or action, not {given_kind!r})"
        )

    key = (package, kind, type_name)
    with _IMPORT_LOCK:
        cached = _IMPORT_CACHE.get(key)
    if cached is not None:
        return cached

    full = f"{package}/{kind}/{type_name}"
    if not _package_exists(package):
        hint = _did_you_mean(package, _interface_index())
        raise InterfaceError(f"no ROS interface package {package!r}{hint}")
    module = _kind_module(package, kind)
    found = getattr(module, type_name, None) if module is not None and not type_name.startswith("_") else None
    if found is None or not _fits_kind(found, kind):
        if given_kind is None:
            other = _other_kind(package, type_name, kind)
            if other is not None:
                raise InterfaceError(
                    f"{text!r} is {_kind_phrase(other)}, expected {_kind_phrase(kind)} (pkg/{kind}/Type)"
                )
        known = _types_in(package, kind, module)
        if type_name in known:  # listed in the ament index, but no Python class for it
            raise InterfaceError(
                f"{full} is listed in the ament index but cannot be imported from Python "
                f"(is {package} built with rosidl_generator_py, and its install sourced?)"
            )
        if not known:
            raise InterfaceError(
                f"{full} is not {_kind_phrase(kind)} of {package} "
                f"({package} has no {_KIND_WORDS[kind]} types)"
            )
        raise InterfaceError(f"{full} is not {_kind_phrase(kind)} of {package}{_did_you_mean(type_name, known)}")
    with _IMPORT_LOCK:
        _IMPORT_CACHE[key] = found
    return found


def describe_type(msg_type: Any) -> str:
    """``"pkg/msg/Type"`` for a generated class (or an instance of one)."""
    cls = msg_type if isinstance(msg_type, type) else type(msg_type)
    module = getattr(cls, "__module__", "") or ""
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in _KIND_WORDS:
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return f"{module}.{cls.__qualname__}" if module else cls.__qualname__


# --------------------------------------------------------------------------- fields_of

# IDL basic type -> (ROS name, element kind)
_BASIC = {
    "boolean": ("boolean", "boolean"),
    "octet": ("byte", "byte"),
    "char": ("char", "char"),
    "wchar": ("wchar", "char"),
    "float": ("float32", "float"),
    "double": ("float64", "float"),
    "long double": ("float128", "float"),
    "int8": ("int8", "integer"),
    "uint8": ("uint8", "integer"),
    "int16": ("int16", "integer"),
    "uint16": ("uint16", "integer"),
    "int32": ("int32", "integer"),
    "uint32": ("uint32", "integer"),
    "int64": ("int64", "integer"),
    "uint64": ("uint64", "integer"),
    "short": ("int16", "integer"),
    "unsigned short": ("uint16", "integer"),
    "long": ("int32", "integer"),
    "unsigned long": ("uint32", "integer"),
    "long long": ("int64", "integer"),
    "unsigned long long": ("uint64", "integer"),
}
_INT_RANGES = {
    f"{sign}int{bits}": ((0, 2 ** bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
    for sign in ("", "u") for bits in (8, 16, 32, 64)
}
_FLOAT32_MAX = 3.4028234663852886e38
# storage the generated setters accept without checking each element again
_ARRAY_TYPECODES = {
    "float32": "f", "float64": "d", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
    "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
}


@dataclass(frozen=True)
class FieldInfo:
    """What one field of a message type holds.

    ``element_kind`` is the kind of the field's value, or of each element for arrays
    and sequences: ``"boolean"``, ``"integer"``, ``"float"``, ``"byte"``, ``"char"``,
    ``"string"``, ``"wstring"`` or ``"message"``. ``container`` is None for a single
    value, ``"array"`` for a fixed size (``float64[9]``), ``"bounded_sequence"``
    (``int32[<=3]``) or ``"sequence"`` (``float64[]``).
    """

    name: str
    type_name: str  # ROS spelling of the whole field type: "float64[9]", "string<=22", "geometry_msgs/msg/Pose[]"
    element_type_name: str  # "float64", "string<=22", "geometry_msgs/msg/Pose"
    element_kind: str
    basic_type: str | None  # ROS name of a non-message element: "float64", "int32", "boolean", "byte", "string", ...
    message_type: type | None  # the nested class when element_kind == "message"
    container: str | None = None
    size: int | None = None  # fixed size of an array, or the bound of a bounded sequence
    string_max_size: int | None = None  # bound of a bounded (w)string element
    idl_type: Any = field(default=None, compare=False, repr=False)

    @property
    def is_message(self) -> bool:
        """True when the field (or each of its elements) is a nested message."""
        return self.element_kind == "message"

    @property
    def is_array(self) -> bool:
        """A fixed-size array (``fixed_size`` elements exactly)."""
        return self.container == "array"

    @property
    def is_sequence(self) -> bool:
        """A variable-length sequence, bounded (``max_size``) or not."""
        return self.container in ("sequence", "bounded_sequence")

    @property
    def is_collection(self) -> bool:
        """An array or a sequence: the value is a list."""
        return self.container is not None

    @property
    def fixed_size(self) -> int | None:
        return self.size if self.container == "array" else None

    @property
    def max_size(self) -> int | None:
        """Most elements allowed (array size or sequence bound); None if unbounded."""
        return self.size if self.container in ("array", "bounded_sequence") else None

    @property
    def value_range(self) -> tuple[float, float] | None:
        """(min, max) of an integer or float32 element; None otherwise."""
        if self.element_kind == "integer":
            return _INT_RANGES[self.basic_type]  # type: ignore[index]
        if self.basic_type == "float32":
            return (-_FLOAT32_MAX, _FLOAT32_MAX)
        return None


def _resolve_namespaced(type_: Any) -> type:
    module_name = ".".join(type_.namespaces)
    try:
        module = importlib.import_module(module_name)
        found = getattr(module, type_.name, None)
        if found is None and "_" in type_.name:  # Fibonacci_Goal lives beside Fibonacci
            base = getattr(module, type_.name.split("_")[0])
            found = getattr(sys.modules[base.__module__], type_.name)
    except Exception as exc:
        raise InterfaceError(
            f"cannot import the nested type {module_name.replace('.', '/')}/{type_.name}: {exc}"
        ) from None
    if not _is_message_class(found):
        raise InterfaceError(f"{module_name.replace('.', '/')}/{type_.name} is not a message type")
    return cast(type, found)


def _element_info(type_: Any) -> tuple[str, str, str | None, type | None, int | None]:
    """(element type name, element kind, basic type, message type, string bound)."""
    if isinstance(type_, idl.BasicType):
        ros_name, kind = _BASIC.get(type_.typename, (type_.typename, "unknown"))
        return ros_name, kind, ros_name, None, None
    if isinstance(type_, idl.AbstractWString):
        bound = getattr(type_, "maximum_size", None)
        return (f"wstring<={bound}" if bound is not None else "wstring"), "wstring", "wstring", None, bound
    if isinstance(type_, idl.AbstractString):
        bound = getattr(type_, "maximum_size", None)
        return (f"string<={bound}" if bound is not None else "string"), "string", "string", None, bound
    if isinstance(type_, idl.NamespacedType):
        nested = _resolve_namespaced(type_)
        return describe_type(nested), "message", None, nested, None
    return type(type_).__name__, "unknown", None, None, None


def _field_info(name: str, type_: Any) -> FieldInfo:
    container = size = None
    element = type_
    suffix = ""
    if isinstance(type_, idl.Array):
        container, size, element, suffix = "array", type_.size, type_.value_type, f"[{type_.size}]"
    elif isinstance(type_, idl.BoundedSequence):
        container, size, element = "bounded_sequence", type_.maximum_size, type_.value_type
        suffix = f"[<={type_.maximum_size}]"
    elif isinstance(type_, idl.UnboundedSequence):
        container, element, suffix = "sequence", type_.value_type, "[]"
    element_name, kind, basic, nested, string_bound = _element_info(element)
    return FieldInfo(
        name=name,
        type_name=element_name + suffix,
        element_type_name=element_name,
        element_kind=kind,
        basic_type=basic,
        message_type=nested,
        container=container,
        size=size,
        string_max_size=string_bound,
        idl_type=type_,
    )


_FIELDS_LOCK = threading.Lock()
_FIELDS_CACHE: dict[type, dict[str, FieldInfo]] = {}


def _interface_parts(cls: type) -> str | None:
    if all(_is_message_class(getattr(cls, p, None)) for p in ("Goal", "Result", "Feedback")):
        return "an action type; use its Goal, Result or Feedback"
    if all(_is_message_class(getattr(cls, p, None)) for p in ("Request", "Response")):
        return "a service type; use its Request or Response"
    return None


def _fields(msg_type: Any) -> dict[str, FieldInfo]:
    """Cached field table (shared: do not modify)."""
    with _FIELDS_LOCK:
        cached = _FIELDS_CACHE.get(msg_type)
    if cached is not None:
        return cached
    if not _is_message_class(msg_type):
        parts = _interface_parts(msg_type) if isinstance(msg_type, type) else None
        if parts:
            raise InterfaceError(f"{describe_type(msg_type)} is {parts}")
        raise InterfaceError(f"{msg_type!r} is not a ROS message type")
    names = list(msg_type.get_fields_and_field_types())
    slot_types = list(msg_type.SLOT_TYPES)
    if len(names) != len(slot_types):
        raise InterfaceError(f"{describe_type(msg_type)}: field names and SLOT_TYPES do not match")
    table = {name: _field_info(name, type_) for name, type_ in zip(names, slot_types)}
    with _FIELDS_LOCK:
        _FIELDS_CACHE[msg_type] = table
    return table


def fields_of(msg_type: type) -> dict[str, FieldInfo]:
    """Field name -> :class:`FieldInfo`, in declaration order."""
    return dict(_fields(msg_type))


# --------------------------------------------------------------------------- values

def _is_placeholder(value: Any) -> bool:
    return getattr(value, "is_constant", True) is False


def _short(value: Any) -> str:
    return reprlib.repr(value)


def _what(value: Any) -> str:
    """``'abc' (a string)`` and the like, in YAML words."""
    if value is None:
        return "null"
    if isinstance(value, bool) or (numpy is not None and isinstance(value, numpy.bool_)):
        return f"{'true' if value else 'false'} (a boolean)"
    if isinstance(value, numbers.Integral):
        return f"{value} (an integer)"
    if isinstance(value, numbers.Real):
        return f"{value!r} (a float)"
    if isinstance(value, str):
        return f"{_short(value)} (a string)"
    if isinstance(value, (bytes, bytearray)):
        return f"{_short(value)} (bytes)"
    if isinstance(value, Mapping):
        return f"{_short(dict(value))} (a mapping)"
    if isinstance(value, (list, tuple)):
        return f"{_short(list(value))} (a list)"
    if _is_message_class(type(value)):
        return f"a {describe_type(value)} message"
    return f"{_short(value)} (a {type(value).__name__})"


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool) or (numpy is not None and isinstance(value, numpy.bool_))


def _as_list(value: Any) -> list | None:
    """The elements of a list-like value (list, tuple, array.array, numpy array), else None."""
    if isinstance(value, list):
        return value
    if isinstance(value, (tuple, array.array)):
        return list(value)
    if numpy is not None and isinstance(value, numpy.ndarray) and value.ndim:
        return value.tolist() if value.ndim == 1 else list(value)
    return None


_EXPECT = {
    "boolean": "true or false",
    "integer": "an integer",
    "float": "a number",
    "byte": "an integer from 0 to 255",
    "char": "a single character",
    "string": "a string",
    "wstring": "a string",
}


def _convert_basic(info: FieldInfo, value: Any, path: tuple) -> Any:
    """``value`` as the field's element type wants it, or InterfaceError."""
    kind = info.element_kind
    label = info.element_type_name

    def wrong() -> InterfaceError:
        return InterfaceError(f"expected {label} ({_EXPECT.get(kind, 'a value')}), got {_what(value)}", path)

    if kind == "boolean":
        if _is_bool(value):
            return bool(value)
        raise wrong()
    if kind == "integer":
        if _is_bool(value) or not isinstance(value, numbers.Integral):
            raise wrong()
        number = int(value)
        low, high = _INT_RANGES[info.basic_type]  # type: ignore[index]
        if not low <= number <= high:
            raise InterfaceError(f"{number} is out of range for {label} ({low} to {high})", path)
        return number
    if kind == "float":
        if _is_bool(value) or not isinstance(value, numbers.Real):
            raise wrong()
        try:
            real = float(value)
        except OverflowError:
            raise InterfaceError(f"{_short(value)} is out of range for {label}", path) from None
        if info.basic_type == "float32" and math.isfinite(real) and abs(real) > _FLOAT32_MAX:
            raise InterfaceError(
                f"{real!r} is out of range for float32 (at most {_FLOAT32_MAX:g} in size)", path
            )
        return real
    if kind == "byte":
        if isinstance(value, (bytes, bytearray)) and len(value) == 1:
            return bytes(value)
        if _is_bool(value) or not isinstance(value, numbers.Integral):
            raise wrong()
        if not 0 <= int(value) <= 255:
            raise InterfaceError(f"{int(value)} is out of range for byte (0 to 255)", path)
        return bytes((int(value),))
    if kind == "char":
        if isinstance(value, str) and len(value) == 1:
            return value
        raise wrong()
    if kind in ("string", "wstring"):
        if not isinstance(value, str):
            raise wrong()
        bound = info.string_max_size
        if bound is not None and len(value) > bound:
            raise InterfaceError(
                f"{label} allows at most {bound} characters, got {len(value)}: {_short(value)}", path
            )
        return value
    raise InterfaceError(f"fields of type {label} are not supported", path)  # pragma: no cover


class _Walker:
    """Checks (``build=False``) or builds (``build=True``) message values."""

    def __init__(self, build: bool) -> None:
        self.build = build

    def placeholder(self, value: Any, path: tuple) -> bool:
        if not _is_placeholder(value):
            return False
        if self.build:
            raise InterfaceError(f"value not known (an unrendered {type(value).__name__})", path)
        return True

    def message(self, msg_type: type, values: Any, path: tuple) -> Any:
        if self.placeholder(values, path):
            return None
        if values is None:
            values = {}
        if isinstance(values, msg_type):
            return values
        fields = _fields(msg_type)
        if not isinstance(values, Mapping):
            listing = ", ".join(fields) or "no fields"
            raise InterfaceError(
                f"expected {describe_type(msg_type)} (a mapping of its fields: {listing}), got {_what(values)}",
                path,
            )
        msg = self.new(msg_type, path) if self.build else None
        for key, value in values.items():
            here = (*path, key)
            if not isinstance(key, str):
                raise InterfaceError(f"field names must be strings, not {_what(key)}", here)
            info = fields.get(key)
            if info is None:
                listing = ", ".join(fields) or "none"
                raise InterfaceError(
                    f"{describe_type(msg_type)} has no field {key!r}{_did_you_mean(key, fields)}; "
                    f"its fields are: {listing}",
                    here,
                )
            converted = self.field(info, value, here)
            if self.build:
                self.assign(msg, info, converted, here)
        return msg

    @staticmethod
    def new(msg_type: type, path: tuple) -> Any:
        try:
            try:
                return msg_type(check_fields=True)  # let the setters check too (Jazzy and later)
            except TypeError:  # pragma: no cover - generators without check_fields
                return msg_type()
        except Exception as exc:  # pragma: no cover - broken generated code
            raise InterfaceError(f"cannot create a {describe_type(msg_type)}: {exc}", path) from None

    @staticmethod
    def assign(msg: Any, info: FieldInfo, value: Any, path: tuple) -> None:
        try:
            setattr(msg, info.name, value)
            return
        except (AssertionError, TypeError, ValueError, OverflowError) as exc:
            problem = exc
        if isinstance(value, array.array) or (numpy is not None and isinstance(value, numpy.ndarray)):
            try:  # storage the setter did not like: let it convert a plain list itself
                setattr(msg, info.name, value.tolist())
                return
            except (AssertionError, TypeError, ValueError, OverflowError) as exc:
                problem = exc
        detail = str(problem).split(" and each ")[0] or type(problem).__name__
        raise InterfaceError(f"value does not fit {info.type_name}: {detail}", path) from None

    def field(self, info: FieldInfo, value: Any, path: tuple) -> Any:
        if self.placeholder(value, path):
            return None
        if info.container is None:
            if info.is_message:
                return self.message(info.message_type, value, path)  # type: ignore[arg-type]
            if isinstance(value, Mapping):
                raise InterfaceError(
                    f"{info.name!r} is a {info.type_name} field, not a message: got {_what(value)}", path
                )
            if _as_list(value) is not None:
                raise InterfaceError(
                    f"{info.name!r} is a single {info.type_name}, not a list: got {_what(value)}", path
                )
            return _convert_basic(info, value, path)
        return self.collection(info, value, path)

    def collection(self, info: FieldInfo, value: Any, path: tuple) -> Any:
        raw_bytes = isinstance(value, (bytes, bytearray)) and (
            info.element_kind == "byte" or info.basic_type == "uint8"
        )
        if raw_bytes:
            return self.raw_bytes(info, bytes(value), path)
        items = _as_list(value)
        if items is None:
            raise InterfaceError(f"expected {info.type_name} (a list), got {_what(value)}", path)
        count = len(items)
        if info.container == "array" and count != info.size:
            raise InterfaceError(
                f"expected exactly {info.size} items for {info.type_name}, got {count}", path
            )
        if info.container == "bounded_sequence" and count > info.size:  # type: ignore[operator]
            raise InterfaceError(f"{info.type_name} allows at most {info.size} items, got {count}", path)
        if info.is_message:
            nested: type = info.message_type  # type: ignore[assignment]
            converted = [self.message(nested, item, (*path, i)) for i, item in enumerate(items)]
        else:
            converted = []
            for index, item in enumerate(items):
                here = (*path, index)
                if self.placeholder(item, here):
                    converted.append(None)
                    continue
                if isinstance(item, Mapping) or _as_list(item) is not None:
                    raise InterfaceError(
                        f"expected {info.element_type_name} ({_EXPECT.get(info.element_kind, 'a value')}), "
                        f"got {_what(item)}",
                        here,
                    )
                converted.append(_convert_basic(info, item, here))
        if not self.build:
            return None
        typecode = _ARRAY_TYPECODES.get(info.basic_type or "") if info.element_kind in ("integer", "float") else None
        if typecode is None:
            return converted
        if info.container == "array" and numpy is not None:
            return numpy.array(converted, dtype=getattr(numpy, info.basic_type))  # type: ignore[arg-type]
        return array.array(typecode, converted)


    def raw_bytes(self, info: FieldInfo, data: bytes, path: tuple) -> Any:
        """A bytes value for a byte[] or uint8[] field: every byte fits, only the length counts."""
        count = len(data)
        if info.container == "array" and count != info.size:
            raise InterfaceError(
                f"expected exactly {info.size} items for {info.type_name}, got {count}", path
            )
        if info.container == "bounded_sequence" and count > info.size:  # type: ignore[operator]
            raise InterfaceError(f"{info.type_name} allows at most {info.size} items, got {count}", path)
        if not self.build:
            return None
        if info.element_kind == "byte":
            return [data[i:i + 1] for i in range(count)]
        if info.container == "array" and numpy is not None:
            return numpy.frombuffer(data, dtype=numpy.uint8).copy()
        return array.array("B", data)


def check_values(msg_type: type, values: Any, path: tuple[str | int, ...] = ()) -> None:
    """Check a nested dict (from YAML) against ``msg_type``; raises :class:`InterfaceError`.

    Placeholders (objects whose ``is_constant`` is False) are not type-checked, but
    the field names leading to them are.
    """
    _Walker(build=False).message(msg_type, values, tuple(path))


def build_message(msg_type: type, values: Mapping[str, Any] | None) -> Any:
    """A new ``msg_type`` filled from nested dicts and lists; raises :class:`InterfaceError`.

    Fields not given keep their defaults. A message instance of the right type is
    taken as it is, for the whole message or for any nested field.
    """
    return _Walker(build=True).message(msg_type, values, ())
