"""Safe, fast expressions for tree files (``battery < 0.2``, ``len(path.poses) > 0``).

Tree files are untrusted input, so an expression is parsed with :mod:`ast`, checked
against a whitelist and compiled ONCE into nested closures; no Python code object is
ever built from user text. Plain one-line ASCII expressions (nearly all of a tree's)
skip ast: a small recursive-descent parser builds the same closures from the same node
builders, and hands anything else, and every error, to the ast path. Every operation
that could take long or allocate a lot is bounded: at compile time when its operands
are constant, otherwise when evaluated. Evaluation runs on every tick, so the closures
are specialised to keep it cheap.
"""
from __future__ import annotations

import array
import ast
import collections
import itertools
import keyword
import operator
import re
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

from bt_ros.bounds import MAX_INT_BITS, MAX_ITEMS, MAX_TEXT_LENGTH, expanded_items, text_problem, value_problem
from bt_ros.suggest import closest

__all__ = [
    "ALLOWED_FUNCTIONS",
    "EvaluationError",
    "Expression",
    "ExpressionError",
    "compile_expression",
]

MAX_SOURCE_LENGTH = 2000
MAX_DEPTH = 50
MAX_NODES = 500
MAX_SEQUENCE_LENGTH = 10_000
MAX_ROUND_DIGITS = 1000

ALLOWED_FUNCTIONS: frozenset[str] = frozenset({"abs", "len", "max", "min", "round"})
_ALLOWED_TEXT = ", ".join(sorted(ALLOWED_FUNCTIONS))
# YAML authors write true/false/null; Python spellings are ast.Constant already.
_NAMED_CONSTANTS: dict[str, Any] = {"true": True, "false": False, "null": None}
_SHOWN_SOURCE = 200  # longer sources are shortened in error text


def _shorten(source: str) -> str:
    """Keep error text readable even for megabyte-long untrusted input."""
    return source if len(source) <= _SHOWN_SOURCE else source[:_SHOWN_SOURCE] + "..."


class ExpressionError(ValueError):
    """A compile-time problem in an expression."""

    def __init__(self, message: str, source: str, column: int | None = None) -> None:
        super().__init__(message, source, column)  # all args, so it pickles
        self.message = message
        self.source = source
        self.column = column

    def __str__(self) -> str:
        text = f"{self.message} in expression {_shorten(self.source)!r}"
        if self.column is not None:
            text += f" at column {self.column + 1}"
        return text


class EvaluationError(Exception):
    """A run-time problem (unknown name, missing key/attribute, type error, bound exceeded)."""

    def __init__(self, message: str, source: str | None) -> None:
        super().__init__(message, source)
        self.message = message
        self.source = source  # None when no expression is involved (a refused write)

    def __str__(self) -> str:
        if self.source is None:
            return self.message
        return f"{self.message} (expression {_shorten(self.source)!r})"


class _Fault(Exception):
    """Raised inside the closures, which do not know the source; evaluate() adds it."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class _Refusal(_Fault):
    """An operation refused for its cost or danger: a compile error when constant."""


Evaluator = Callable[[Mapping[str, Any]], Any]


class _Const:
    """A compile-time value; parents specialise on it instead of calling a closure."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value


_Compiled = Evaluator | _Const
_NO_NAMES: Mapping[str, Any] = {}


# --- bounded operations ----------------------------------------------------------

# Types whose ``* int`` repeats them (numpy arrays multiply element-wise, so not those).
_REPEATABLE = (str, bytes, bytearray, list, tuple, array.array, collections.deque)
_FLAT = (str, bytes, bytearray, array.array)
_CONTAINERS = (list, tuple, collections.deque, set, frozenset, dict)


def _weight(value: Any, seen: dict[int, int]) -> int:
    """Items in ``value``, counting nested items and characters.

    ``[[0] * 10000] * 10000`` is small in memory (one inner list, shared) but its str()
    or a comparison walks 10**8 items, so shared objects count once per reference;
    ``seen`` keeps the walk itself linear in the number of distinct objects.
    """
    if isinstance(value, _FLAT):
        return max(1, len(value))
    if not isinstance(value, _CONTAINERS):
        return 1
    known = seen.get(id(value))
    if known is None:
        seen[id(value)] = 1  # a reference cycle counts once instead of looping
        items = itertools.chain.from_iterable(value.items()) if isinstance(value, dict) else value
        known = seen[id(value)] = max(1, sum(_weight(item, seen) for item in items))
    return known


def _check_repeat(sequence: Any, count: int) -> None:
    if count <= 0:
        return
    size = _weight(sequence, {}) * count
    if size > MAX_SEQUENCE_LENGTH:
        raise _Refusal(
            f"repetition would create {size} items (limit {MAX_SEQUENCE_LENGTH})"
        )


_NUMBERS = frozenset({int, float, bool})
# Results that can grow without bound when a tree feeds them back each tick.
_BUILT = frozenset({list, tuple, dict, set, frozenset, collections.deque})
_DEEP = _BUILT  # containers whose ==, < and hash() walk every nested element
_HASHED = frozenset({dict, set, frozenset})


def _check_built(value: Any) -> Any:
    """Refuse a built container over the limits of :mod:`bt_ros.bounds` (it is at most
    about MAX_ITEMS elements, so measuring costs no more than building it)."""
    problem = value_problem(value)
    if problem is not None:
        raise _Refusal(f"result {problem}")
    return value


def _add(a: Any, b: Any) -> Any:
    """``a + b`` refusing text over MAX_TEXT_LENGTH and containers over MAX_ITEMS."""
    cls = a.__class__
    if cls in _NUMBERS:
        return a + b
    if cls is str:
        if b.__class__ is str and len(a) + len(b) > MAX_TEXT_LENGTH:
            raise _Refusal(
                f"result would be {len(a) + len(b):,} characters; the limit is {MAX_TEXT_LENGTH:,}"
            )
        return a + b
    result = a + b
    if result.__class__ in _BUILT:
        _check_built(result)
    elif isinstance(result, (bytes, bytearray, array.array)) and len(result) > MAX_TEXT_LENGTH:
        raise _Refusal(f"result would be {len(result):,} long; the limit is {MAX_TEXT_LENGTH:,}")
    return result


def _too_costly(what: str) -> _Refusal:
    return _Refusal(
        f"{what} would walk more than {MAX_ITEMS:,} nested items (a part used twice counts twice)"
    )


def _bounded(op: Callable[[Any, Any], Any], what: str) -> Callable[[Any, Any], Any]:
    """``op`` (==, <, ...) refusing to compare two containers that both expand past
    MAX_ITEMS: Python compares ``[w, w]`` nested 40 deep in 2**40 steps. The work is
    at most the smaller side, so one side under the limit is enough."""
    def compare(a: Any, b: Any) -> Any:
        if a.__class__ in _DEEP and b.__class__ in _DEEP and expanded_items(a) is None:
            if expanded_items(b) is None:
                raise _too_costly(f"comparison with {what!r}")
        return op(a, b)
    return compare


def _check_membership(a: Any, b: Any) -> None:
    """``a in b`` hashes ``a`` (dicts, sets) or compares it with each item of ``b``,
    each comparison costing at most the smaller side: at most size(a) * len(b), and
    at most size(b)."""
    if b.__class__ in _HASHED:
        if expanded_items(a) is None:
            raise _too_costly("'in'")
    elif b.__class__ in _DEEP:
        size = expanded_items(a)
        if (size is None or (size + 1) * len(b) > MAX_ITEMS) and expanded_items(b) is None:
            raise _too_costly("'in'")


def _mul(a: Any, b: Any) -> Any:
    """``a * b`` refusing huge integers and long repetitions."""
    if isinstance(a, int):
        if isinstance(b, int):
            if a.bit_length() + b.bit_length() > MAX_INT_BITS:
                raise _Refusal(f"integer product would exceed {MAX_INT_BITS} bits")
        elif isinstance(b, _REPEATABLE):
            _check_repeat(b, a)
    elif isinstance(b, int) and isinstance(a, _REPEATABLE):
        _check_repeat(a, b)
    return a * b


def _pow(a: Any, b: Any) -> Any:
    """``a ** b`` refusing integer results over the bit limit (float pow is O(1))."""
    if isinstance(a, int) and isinstance(b, int) and b > 0 and (a > 1 or a < -1):
        if a.bit_length() * b > MAX_INT_BITS:
            raise _Refusal(f"power would exceed {MAX_INT_BITS} bits")
    return a ** b


def _mod(a: Any, b: Any) -> Any:
    """Numeric ``%`` only: printf-style widths like ``'%*d'`` can allocate gigabytes."""
    if isinstance(a, (str, bytes, bytearray)):
        raise _Refusal("string formatting with '%' is not allowed")
    return a % b


def _round_to(number: Any, ndigits: Any) -> Any:
    """``round(n, d)`` computes ``10 ** |d|`` for ints, so bound ``d``."""
    if isinstance(ndigits, int) and not -MAX_ROUND_DIGITS <= ndigits <= MAX_ROUND_DIGITS:
        raise _Refusal(f"round() digits must be within ±{MAX_ROUND_DIGITS}")
    return round(number, ndigits)


def _contains(a: Any, b: Any) -> bool:
    if a.__class__ in _DEEP:
        _check_membership(a, b)
    return a in b


def _not_contains(a: Any, b: Any) -> bool:
    if a.__class__ in _DEEP:
        _check_membership(a, b)
    return a not in b


_BINARY_SYMBOLS: dict[type[ast.operator], str] = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
    ast.Mod: "%", ast.Pow: "**", ast.MatMult: "@", ast.BitAnd: "&", ast.BitOr: "|",
    ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>",
}
_BINARY_OPS: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: _add, ast.Sub: operator.sub, ast.Mult: _mul,
    ast.Div: operator.truediv, ast.FloorDiv: operator.floordiv, ast.Mod: _mod,
    ast.Pow: _pow,
}
_UNARY_OPS: dict[type[ast.unaryop], Callable[[Any], Any]] = {
    ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_,
}
_COMPARE_OPS: dict[type[ast.cmpop], Callable[[Any, Any], Any]] = {
    ast.Eq: _bounded(operator.eq, "=="), ast.NotEq: _bounded(operator.ne, "!="),
    ast.Lt: _bounded(operator.lt, "<"), ast.LtE: _bounded(operator.le, "<="),
    ast.Gt: _bounded(operator.gt, ">"), ast.GtE: _bounded(operator.ge, ">="),
    ast.In: _contains, ast.NotIn: _not_contains, ast.Is: operator.is_,
    ast.IsNot: operator.is_not,
}
_FUNCTIONS: dict[str, Callable[..., Any]] = {
    "abs": abs, "len": len, "max": max, "min": min, "round": round,
}
_ARITY: dict[str, tuple[int, int | None, str]] = {
    "abs": (1, 1, "1 argument"), "len": (1, 1, "1 argument"),
    "round": (1, 2, "1 or 2 arguments"),
    "min": (1, None, "at least 1 argument"), "max": (1, None, "at least 1 argument"),
}
_REFUSED_NAMES: dict[type[ast.AST], str] = {
    ast.Lambda: "lambda", ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension", ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression", ast.NamedExpr: "assignment expression (:=)",
    ast.JoinedStr: "f-string", ast.FormattedValue: "f-string", ast.Await: "await",
    ast.Yield: "yield", ast.YieldFrom: "yield from", ast.Starred: "starred expression (*)",
    ast.Slice: "slice outside [...]",
}


# --- closure builders ------------------------------------------------------------

_IMMUTABLE_TYPES = (bool, int, float, complex, str, type(None))


def _is_immutable(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(_is_immutable(item) for item in value)
    return isinstance(value, _IMMUTABLE_TYPES)


def _fresh(value: Any) -> Any:
    """Copy a folded list/dict/set so no caller can mutate a shared constant."""
    if isinstance(value, list):
        return [_fresh(item) for item in value]
    if isinstance(value, dict):
        return {key: _fresh(item) for key, item in value.items()}
    if isinstance(value, set):
        return set(value)
    if isinstance(value, tuple):
        return tuple(_fresh(item) for item in value)
    return value


def _as_fn(node: _Compiled) -> Evaluator:
    """An evaluator for a child whose value may escape to the caller."""
    if type(node) is not _Const:
        return cast(Evaluator, node)
    value = node.value
    if _is_immutable(value):
        def constant(ns: Mapping[str, Any]) -> Any:
            return value
        return constant

    def fresh_constant(ns: Mapping[str, Any]) -> Any:
        return _fresh(value)
    return fresh_constant


def _binary(op: Callable[[Any, Any], Any], left: _Compiled, right: _Compiled) -> Evaluator:
    """``op(left, right)`` with a constant side used directly (ops never return it)."""
    if isinstance(right, _Const) and not isinstance(left, _Const):
        right_value = right.value

        def with_constant_right(ns: Mapping[str, Any]) -> Any:
            return op(left(ns), right_value)
        return with_constant_right
    if isinstance(left, _Const) and not isinstance(right, _Const):
        left_value = left.value

        def with_constant_left(ns: Mapping[str, Any]) -> Any:
            return op(left_value, right(ns))
        return with_constant_left
    left_fn, right_fn = _as_fn(left), _as_fn(right)

    def binary(ns: Mapping[str, Any]) -> Any:
        return op(left_fn(ns), right_fn(ns))
    return binary


def _step(key: str, amount: int | float) -> Evaluator:
    def step(ns: Mapping[str, Any]) -> Any:
        return ns[key] + amount
    return step


def _name_against_constant(op: type[ast.cmpop], key: str, value: Any) -> Evaluator | None:
    """``battery < 0.2``, the commonest condition, as one frame with inline bytecode
    (about twice as fast as an itemgetter plus an operator call)."""
    if op is ast.Lt:
        def lt(ns: Mapping[str, Any]) -> Any:
            return ns[key] < value
        return lt
    if op is ast.LtE:
        def le(ns: Mapping[str, Any]) -> Any:
            return ns[key] <= value
        return le
    if op is ast.Gt:
        def gt(ns: Mapping[str, Any]) -> Any:
            return ns[key] > value
        return gt
    if op is ast.GtE:
        def ge(ns: Mapping[str, Any]) -> Any:
            return ns[key] >= value
        return ge
    if op is ast.Eq:
        def eq(ns: Mapping[str, Any]) -> Any:
            return ns[key] == value
        return eq
    if op is ast.NotEq:
        def ne(ns: Mapping[str, Any]) -> Any:
            return ns[key] != value
        return ne
    return None


def _chain(ops: list[Callable[[Any, Any], Any]], operands: list[Evaluator]) -> Evaluator:
    """``a < b <= c``: each operand evaluated once, stopping at the first false result."""
    first, rest = operands[0], list(zip(ops, operands[1:]))

    def chain(ns: Mapping[str, Any]) -> Any:
        left = first(ns)
        result: Any = True
        for op, operand in rest:
            right = operand(ns)
            result = op(left, right)
            if not result:
                return result
            left = right
        return result
    return chain


def _and(operands: list[Evaluator]) -> Evaluator:
    if len(operands) == 2:
        first, second = operands

        def both(ns: Mapping[str, Any]) -> Any:
            return first(ns) and second(ns)
        return both
    *leading, last = operands

    def all_of(ns: Mapping[str, Any]) -> Any:
        for operand in leading:
            value = operand(ns)
            if not value:
                return value
        return last(ns)
    return all_of


def _or(operands: list[Evaluator]) -> Evaluator:
    if len(operands) == 2:
        first, second = operands

        def either(ns: Mapping[str, Any]) -> Any:
            return first(ns) or second(ns)
        return either
    *leading, last = operands

    def any_of(ns: Mapping[str, Any]) -> Any:
        for operand in leading:
            value = operand(ns)
            if value:
                return value
        return last(ns)
    return any_of


_MAPPING_TYPES: dict[type, bool] = {dict: True}  # isinstance(x, Mapping) costs ~300 ns


def _is_mapping_type(cls: type) -> bool:
    known = issubclass(cls, Mapping)
    if len(_MAPPING_TYPES) < 1024:
        _MAPPING_TYPES[cls] = known
    return known


def _keys_hint(mapping: Any) -> str:
    try:
        keys = [repr(key) for key, _ in zip(mapping, range(11))]
    except Exception:  # a hint must never hide the real error
        return ""
    if not keys:
        return " (it is empty)"
    shown = ", ".join(keys[:10]) + (", ..." if len(keys) > 10 else "")
    return f" (keys: {shown})"


def _attribute(value: Evaluator, attr: str, what: str) -> Evaluator:
    """``a.b``: a key of a Mapping (blackboard dicts), else an attribute (ROS messages)."""
    def get_attribute(ns: Mapping[str, Any]) -> Any:
        obj = value(ns)
        is_mapping = _MAPPING_TYPES.get(type(obj))
        if is_mapping is None:
            is_mapping = _is_mapping_type(type(obj))
        if is_mapping:
            try:
                return obj[attr]
            except KeyError:
                raise _Fault(f"no key {attr!r} in {what}{_keys_hint(obj)}") from None
        try:
            return getattr(obj, attr)
        except AttributeError:
            raise _Fault(
                f"{what} ({type(obj).__name__}) has no attribute {attr!r}"
            ) from None
    return get_attribute


def _lookup_failure(error: LookupError, container: Any, key: Any, what: str) -> _Fault:
    if isinstance(error, KeyError):
        return _Fault(f"no key {key!r} in {what}{_keys_hint(container)}")
    try:
        length = f" (length {len(container)})"
    except Exception:  # a hint must never hide the real error
        length = ""
    return _Fault(f"index {key!r} out of range for {what}{length}")


def _index(container: Evaluator, index: _Compiled, what: str) -> Evaluator:
    if isinstance(index, _Const):
        key = index.value

        def get_constant_item(ns: Mapping[str, Any]) -> Any:
            obj = container(ns)
            try:
                return obj[key]
            except LookupError as error:
                raise _lookup_failure(error, obj, key, what) from None
        return get_constant_item

    def get_item(ns: Mapping[str, Any]) -> Any:
        obj = container(ns)
        item = index(ns)
        try:
            return obj[item]
        except LookupError as error:
            raise _lookup_failure(error, obj, item, what) from None
    return get_item


def _none(ns: Mapping[str, Any]) -> None:
    return None


def _slice(container: Evaluator, lower: Evaluator, upper: Evaluator, step: Evaluator) -> Evaluator:
    def get_slice(ns: Mapping[str, Any]) -> Any:
        return container(ns)[lower(ns):upper(ns):step(ns)]
    return get_slice


def _call(name: str, args: list[Evaluator]) -> Evaluator:
    function: Callable[..., Any] = _round_to if name == "round" and len(args) == 2 else _FUNCTIONS[name]
    if len(args) == 1:
        (only,) = args

        def call_one(ns: Mapping[str, Any]) -> Any:
            return function(only(ns))
        return call_one
    if len(args) == 2:
        first, second = args

        def call_two(ns: Mapping[str, Any]) -> Any:
            return function(first(ns), second(ns))
        return call_two

    def call_many(ns: Mapping[str, Any]) -> Any:
        return function(*[arg(ns) for arg in args])
    return call_many


# --- node builders (shared by the AST compiler and the fast parser) ----------------
#
# Each takes its children already compiled and returns the node's closure, or its
# value when every child is constant. A _Refusal (constants crossing a bound) goes
# up to the caller, which knows where the node is and reports it there.


def _folded(fn: Evaluator, children: Sequence[_Compiled]) -> _Compiled:
    """Evaluate once now when every input is constant."""
    for child in children:  # (a loop, not all(...): this runs for every node)
        if type(child) is not _Const:
            return fn
    try:
        return _Const(fn(_NO_NAMES))
    except _Refusal:
        raise
    except Exception:  # e.g. 1/0: like Python, fail when (if ever) evaluated
        return fn


def _getter_key(compiled: _Compiled) -> str:
    """The name that a bare name's itemgetter (see visit_Name) reads."""
    return cast(str, cast(Any, compiled).__reduce__()[1][0])


def _build_binop(
    op_type: type[ast.operator], left: _Compiled, right: _Compiled, key: str | None = None
) -> _Compiled:
    """``key``: the name ``left`` reads when it is a bare name (else found from it)."""
    if (type(left) is operator.itemgetter and type(right) is _Const
            and type(right.value) in (int, float) and (op_type is ast.Add or op_type is ast.Sub)
            and abs(right.value) < 2**64):
        # ``count + 1``: adding a small number cannot blow up, so no bound check is due.
        return _step(key or _getter_key(left), right.value if op_type is ast.Add else -right.value)
    fn = _binary(_BINARY_OPS[op_type], left, right)
    if type(left) is not _Const or type(right) is not _Const:
        return fn  # (what _folded would say)
    return _folded(fn, (left, right))


def _build_unary(op: Callable[[Any], Any], operand: _Compiled) -> _Compiled:
    operand_fn = _as_fn(operand)

    def unary(ns: Mapping[str, Any]) -> Any:
        return op(operand_fn(ns))
    return _folded(unary, (operand,))


def _build_boolop(is_and: bool, values: list[_Compiled]) -> _Compiled:
    combine = _and if is_and else _or
    return _folded(combine(list(map(_as_fn, values))), values)


def _build_compare(
    op_types: list[type[ast.cmpop]], operands: list[_Compiled], key: str | None = None
) -> _Compiled:
    """``key``: the name the first operand reads when it is a bare name (else found from it)."""
    if len(op_types) > 1:
        ops = [_COMPARE_OPS[op_type] for op_type in op_types]
        return _folded(_chain(ops, list(map(_as_fn, operands))), operands)
    left, right = operands
    if type(left) is operator.itemgetter and type(right) is _Const:
        fast = _name_against_constant(op_types[0], key or _getter_key(left), right.value)
        if fast is not None:
            return fast  # (a name is not constant: nothing to fold)
    fn = _binary(_COMPARE_OPS[op_types[0]], left, right)
    if type(left) is not _Const or type(right) is not _Const:
        return fn
    return _folded(fn, operands)


def _build_ifexp(test_part: _Compiled, body_part: _Compiled, orelse_part: _Compiled) -> _Compiled:
    test, body, orelse = _as_fn(test_part), _as_fn(body_part), _as_fn(orelse_part)

    def choose(ns: Mapping[str, Any]) -> Any:
        return body(ns) if test(ns) else orelse(ns)
    return _folded(choose, (test_part, body_part, orelse_part))


def _build_call(name: str, args: list[_Compiled]) -> _Compiled:
    return _folded(_call(name, [_as_fn(arg) for arg in args]), args)


def _build_attribute(value: _Compiled, attr: str, what: str) -> _Compiled:
    return _folded(_attribute(_as_fn(value), attr, what), (value,))


def _build_index(container: _Compiled, index: _Compiled, what: str) -> _Compiled:
    return _folded(_index(_as_fn(container), index, what), (container, index))


def _build_slice(
    container: _Compiled, lower: _Compiled | None, upper: _Compiled | None, step: _Compiled | None
) -> _Compiled:
    bounds = (lower, upper, step)
    fn = _slice(_as_fn(container), *(_none if b is None else _as_fn(b) for b in bounds))
    return _folded(fn, [container, *(b for b in bounds if b is not None)])


def _build_list(items: list[_Compiled]) -> _Compiled:
    fns = [_as_fn(item) for item in items]

    def build_list(ns: Mapping[str, Any]) -> list[Any]:
        return _check_built([fn(ns) for fn in fns])
    return _folded(build_list, items)


def _build_tuple(items: list[_Compiled]) -> _Compiled:
    fns = [_as_fn(item) for item in items]

    def build_tuple(ns: Mapping[str, Any]) -> tuple[Any, ...]:
        return _check_built(tuple([fn(ns) for fn in fns]))
    return _folded(build_tuple, items)


# --- compiler --------------------------------------------------------------------

def _refused_node(compiler: _Compiler, node: ast.expr) -> _Compiled:
    what = _REFUSED_NAMES.get(type(node), type(node).__name__)
    raise compiler.error(f"{what} is not allowed", node)


#: (compiler class, AST node type) -> the unbound visit_ method, or _refused_node.
_VISITORS: dict[tuple[type, type], Callable[[Any, Any], _Compiled]] = {}


class _Compiler:
    """Checks one parsed expression against the whitelist and builds its closures."""

    def __init__(self, source: str, text: str, offset: int) -> None:
        self.source = source  # as given, for error reports
        self.text = text  # what is parsed: source without leading whitespace
        self.offset = offset  # len(source) - len(text)
        self.names: set[str] = set()
        self.line_starts = [0] + [m.end() for m in re.finditer(r"\r\n|\r|\n", text)]
        self.ascii = text.isascii()  # then a byte column is a character column

    # positions: ast reports UTF-8 byte columns; errors report characters into source

    def _position(self, lineno: int, byte_column: int) -> int:
        start = self.line_starts[min(lineno, len(self.line_starts)) - 1]
        if self.ascii:
            return min(start + byte_column, len(self.text))
        chunk = self.text[start:start + byte_column].encode("utf-8")[:byte_column]
        return start + len(chunk.decode("utf-8", "ignore"))

    def start(self, node: ast.AST) -> int:
        located = cast(Any, node)  # every node the compiler reports on is an expr (it has a position)
        return self._position(located.lineno, located.col_offset)

    def end(self, node: ast.AST) -> int:
        located = cast(Any, node)
        return self._position(located.end_lineno, located.end_col_offset)

    def segment(self, node: ast.AST) -> str:
        return self.text[self.start(node):self.end(node)]

    def error(self, message: str, at: ast.AST | int | None = None) -> ExpressionError:
        if isinstance(at, ast.AST):
            at = self.start(at)
        return ExpressionError(message, self.source, None if at is None else self.offset + at)

    def parse(self) -> ast.expr:
        try:
            with warnings.catch_warnings():  # e.g. SyntaxWarning for `x is 1`
                warnings.simplefilter("ignore")
                return ast.parse(self.text, mode="eval").body
        except SyntaxError as exc:
            at = None
            if exc.lineno is not None and exc.offset is not None:
                line = min(exc.lineno, len(self.line_starts)) - 1
                at = min(self.line_starts[line] + max(exc.offset - 1, 0), len(self.text))
                if exc.offset < 1:  # Python 3.11 (eval mode) says 0 for "ended too early"
                    at = len(self.text.rstrip())
            raise self.error(f"syntax error: {exc.msg}", at) from None
        except RecursionError:
            raise self.error("expression is nested too deeply to parse") from None
        except (MemoryError, ValueError, OverflowError) as exc:  # ValueError: bad unicode
            raise self.error(
                f"expression cannot be parsed ({type(exc).__name__}: {exc})"
            ) from None

    def check_brackets(self) -> None:
        """Refuse deep bracket nesting, which ast cannot show: ``((((x))))`` is one Name.

        Runs before ast.parse, whose parser recursion it also spares; strings and
        comments are skipped so brackets inside them do not count.
        """
        text, depth, index = self.text, 0, 0
        if text.count("(") + text.count("[") + text.count("{") <= MAX_DEPTH:
            return  # too few brackets to nest too deeply, in strings or not
        while index < len(text):
            char = text[index]
            if char in "'\"":
                quote = char * 3 if text.startswith(char * 3, index) else char
                index += len(quote)
                while index < len(text) and not text.startswith(quote, index):
                    index += 2 if text[index] == "\\" else 1
                index += len(quote)
                continue
            if char == "#":
                while index < len(text) and text[index] not in "\r\n":
                    index += 1
            elif char in "([{":
                depth += 1
                if depth > MAX_DEPTH:
                    raise self.error(
                        f"brackets are nested too deeply (more than {MAX_DEPTH} levels)", index
                    )
            elif char in ")]}":
                depth -= 1
            index += 1

    def check_size(self, root: ast.expr) -> None:
        """Iterative, since the tree may be far deeper than Python's recursion limit."""
        if len(self.text) <= min(MAX_DEPTH, MAX_NODES):
            # every node owns at least one character of the text (a name, a literal, an
            # operator, a bracket, a comma, a keyword), so n characters hold at most n
            # nodes, nested at most n deep: nothing to refuse
            return
        count = 0
        stack: list[tuple[ast.AST, int]] = [(root, 1)]
        while stack:
            node, depth = stack.pop()
            if isinstance(node, ast.expr):
                count += 1
                if depth > MAX_DEPTH:
                    raise self.error(
                        f"expression is nested too deeply (more than {MAX_DEPTH} levels)", node
                    )
                if count > MAX_NODES:
                    raise self.error(f"expression is too large (more than {MAX_NODES} nodes)")
            stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))

    def fold(self, fn: Evaluator, children: list[_Compiled], at: ast.AST | int) -> _Compiled:
        """Evaluate once now when every input is constant; bounds become compile errors."""
        try:
            return _folded(fn, children)
        except _Refusal as exc:
            raise self.error(exc.message, at) from None

    def visit(self, node: ast.expr) -> _Compiled:
        key = (type(self), type(node))
        visit = _VISITORS.get(key)
        if visit is None:  # looked up once per node type (and compiler class)
            visit = _VISITORS[key] = getattr(type(self), "visit_" + type(node).__name__, _refused_node)
        return visit(self, node)

    def visit_Constant(self, node: ast.Constant) -> _Compiled:
        if type(node.value) is str:
            problem = text_problem(node.value)
            if problem is not None:  # '\ud800' would fail later, when published or logged
                raise self.error(f"string literal {problem}", node)
            return _Const(node.value)
        if node.value is None or type(node.value) in (bool, int, float):
            return _Const(node.value)
        kinds = {bytes: "bytes literal", complex: "complex number"}
        what = kinds.get(type(node.value), repr(node.value))
        raise self.error(f"{what} is not allowed", node)

    def visit_Name(self, node: ast.Name) -> _Compiled:
        name = node.id
        if name in _NAMED_CONSTANTS:
            return _Const(_NAMED_CONSTANTS[name])
        if name.startswith("_"):
            raise self.error(
                f"name {name!r} is not allowed (names starting with '_' are private)", node
            )
        self.names.add(name)
        # A C-level lookup saves a Python frame per name; evaluate() explains its KeyError.
        return operator.itemgetter(name)

    # Children are visited before a node's own checks, so the leftmost problem is reported.

    def visit_Attribute(self, node: ast.Attribute) -> _Compiled:
        value = self.visit(node.value)
        if node.attr.startswith("_"):
            raise self.error(
                f"attribute {node.attr!r} is not allowed (names starting with '_' are private)",
                self.end(node) - len(node.attr),
            )
        try:
            return _build_attribute(value, node.attr, self.segment(node.value))
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_Subscript(self, node: ast.Subscript) -> _Compiled:
        container = self.visit(node.value)
        try:
            if isinstance(node.slice, ast.Slice):
                lower, upper, step = (
                    None if part is None else self.visit(part)
                    for part in (node.slice.lower, node.slice.upper, node.slice.step)
                )
                return _build_slice(container, lower, upper, step)
            index = self.visit(node.slice)
            return _build_index(container, index, self.segment(node.value))
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def operator_at(self, node: ast.BinOp) -> int:
        """Where a binary operator's symbol is: searched only for an error message."""
        symbol = _BINARY_SYMBOLS[type(node.op)]
        found = self.text.find(symbol, self.end(node.left), self.start(node.right))
        return found if found >= 0 else self.start(node)

    def visit_BinOp(self, node: ast.BinOp) -> _Compiled:
        left = self.visit(node.left)
        op_type = type(node.op)
        if op_type not in _BINARY_OPS:
            raise self.error(f"operator {_BINARY_SYMBOLS[op_type]!r} is not allowed", self.operator_at(node))
        right = self.visit(node.right)
        if op_type is ast.Mod and type(left) is _Const and isinstance(left.value, str):
            raise self.error("string formatting with '%' is not allowed", self.operator_at(node))
        try:
            return _build_binop(op_type, left, right)
        except _Refusal as exc:
            raise self.error(exc.message, self.operator_at(node)) from None

    def visit_UnaryOp(self, node: ast.UnaryOp) -> _Compiled:
        op = _UNARY_OPS.get(type(node.op))
        if op is None:
            raise self.error("operator '~' is not allowed", node)
        operand = self.visit(node.operand)
        try:
            return _build_unary(op, operand)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_BoolOp(self, node: ast.BoolOp) -> _Compiled:
        values = [self.visit(value) for value in node.values]
        try:
            return _build_boolop(isinstance(node.op, ast.And), values)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_Compare(self, node: ast.Compare) -> _Compiled:
        operands = [self.visit(node.left), *(self.visit(c) for c in node.comparators)]
        try:
            return _build_compare([type(op) for op in node.ops], operands)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_IfExp(self, node: ast.IfExp) -> _Compiled:
        test, body, orelse = self.visit(node.test), self.visit(node.body), self.visit(node.orelse)
        try:
            return _build_ifexp(test, body, orelse)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_Call(self, node: ast.Call) -> _Compiled:
        func = node.func
        if not isinstance(func, ast.Name):
            at: ast.AST | int = func
            if isinstance(func, ast.Attribute):
                what = f"method {func.attr!r}"
                at = max(self.start(func), self.end(func) - len(func.attr))  # the method's name
            else:
                what = _REFUSED_NAMES.get(type(func), repr(self.segment(func)))
            raise self.error(
                f"calling {what} is not allowed (only {_ALLOWED_TEXT} can be called)", at
            )
        name = func.id
        if name not in ALLOWED_FUNCTIONS:
            message = f"unknown function {name!r}"
            close = closest(name, ALLOWED_FUNCTIONS)
            if close:
                message += f"; did you mean {close!r}?"
            raise self.error(f"{message} (allowed: {_ALLOWED_TEXT})", func)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.error(f"'*' argument is not allowed in {name}()", arg)
        args = [self.visit(arg) for arg in node.args]
        for keyword_node in node.keywords:
            what = "'**' argument" if keyword_node.arg is None else f"keyword argument {keyword_node.arg!r}"
            raise self.error(f"{what} is not allowed in {name}()", keyword_node)
        least, most, expected = _ARITY[name]
        given = len(node.args)
        if given < least or (most is not None and given > most):
            raise self.error(f"{name}() takes {expected}, {given} given", func)
        try:
            return _build_call(name, args)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_List(self, node: ast.List) -> _Compiled:
        items = [self.visit(item) for item in node.elts]
        try:
            return _build_list(items)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_Tuple(self, node: ast.Tuple) -> _Compiled:
        items = [self.visit(item) for item in node.elts]
        try:
            return _build_tuple(items)
        except _Refusal as exc:
            raise self.error(exc.message, node) from None

    def visit_Set(self, node: ast.Set) -> _Compiled:
        items = [self.visit(item) for item in node.elts]
        fns = [_as_fn(item) for item in items]

        def build_set(ns: Mapping[str, Any]) -> set[Any]:
            items = [fn(ns) for fn in fns]
            _check_built(items)  # before hashing them
            return set(items)
        return self.fold(build_set, items, node)

    def visit_Dict(self, node: ast.Dict) -> _Compiled:
        for key, value in zip(node.keys, node.values):
            if key is None:
                raise self.error("dict unpacking (**) is not allowed", value)
        keys = [self.visit(key) for key in node.keys if key is not None]  # None (**) was refused above
        values = [self.visit(value) for value in node.values]
        pairs = [(_as_fn(key), _as_fn(value)) for key, value in zip(keys, values)]

        def build_dict(ns: Mapping[str, Any]) -> dict[Any, Any]:
            items = [(key(ns), value(ns)) for key, value in pairs]
            _check_built(items)  # before hashing the keys
            return dict(items)
        return self.fold(build_dict, keys + values, node)


# --- fast parser -------------------------------------------------------------------
#
# ast.parse alone costs about as much as the whole compile should (8 µs for
# ``x >= -5 and x < 5 + 1000000``), and a tree file holds thousands of distinct
# expressions. So the plain ASCII expressions trees are made of are parsed here, by
# recursive descent over Python's grammar for them, straight into the node builders the
# AST compiler uses: same closures, same folding, same names. It only ever says "not
# mine" (_Fallback): a text with anything else in it, or with a problem of any kind, is
# compiled by the AST compiler, so every error message comes from there.

# Numbers cannot run into a letter, digit or '.' (``1_000``, ``0x1f``, ``1.e5``, ``1j``,
# ``1if`` are the AST compiler's), strings have no backslash, control character or
# prefix, and operators outside the language (``@``, ``&``, ``<<``, ``=``, ``~``, ...)
# are no tokens, so a text holding one is not covered by its tokens and blanks.
_FAST_TOKEN = re.compile(  # (commonest first: the alternatives are tried in turn)
    r"[A-Za-z_]\w*"
    r"|\*\*|//|==|!=|<=|>=|[-+*/%<>()\[\],.:]"
    r"|\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])"  # (an int with leading zeros: see _number)
    r"|'[ -&(-\[\]-~]*'|\"[ !#-\[\]-~]*\"",  # printable ASCII but the quote and backslash
    re.ASCII,
)
# Every AST node owns at least one token, so this many tokens hold at most this many
# nodes nested at most this deep (and as few brackets): check_size and check_brackets
# have nothing to refuse.
_FAST_MAX_TOKENS = min(MAX_DEPTH, MAX_NODES)
_KEYWORDS = frozenset(keyword.kwlist)  # hard keywords: never a name or an attribute
_PYTHON_CONSTANTS: dict[str, Any] = {"True": True, "False": False, "None": None}
_FAST_COMPARE: dict[str, type[ast.cmpop]] = {
    "<": ast.Lt, ">": ast.Gt, "==": ast.Eq, "!=": ast.NotEq, "<=": ast.LtE, ">=": ast.GtE,
    "in": ast.In,
}
_FAST_COMPARE_START = frozenset({*_FAST_COMPARE, "not", "is"})
#: Tokens that make an expression more than arithmetic (see _FastParser.top).
_NOT_ARITHMETIC = frozenset({*_FAST_COMPARE_START, "and", "or", "if", "else"})
# binary operator -> (binding power, node type); ``**`` binds tighter than a sign on its
# left (``-2 ** 2`` is -4) and is right-associative.
_UNARY_POWER = 30
_FAST_BINARY: dict[str, tuple[int, type[ast.operator]]] = {
    "+": (10, ast.Add), "-": (10, ast.Sub),
    "*": (20, ast.Mult), "/": (20, ast.Div), "//": (20, ast.FloorDiv), "%": (20, ast.Mod),
    "**": (40, ast.Pow),
}
_FAST_UNARY: dict[str, Callable[[Any], Any]] = {"-": operator.neg, "+": operator.pos}


class _PlainNames(dict[str, bool]):
    """``_PLAIN_NAMES[token]``: whether a token is a plain blackboard name (an identifier,
    no keyword, not private, not true/false/null); a C-level lookup once cached."""

    def __missing__(self, token: str) -> bool:
        plain = (token[:1].isalpha() and token.isidentifier() and token not in _KEYWORDS
                 and token not in _NAMED_CONSTANTS)
        if len(self) < 4096 and len(token) <= 64:  # bounded: names come from untrusted files
            self[token] = plain
        return plain


_PLAIN_NAMES = _PlainNames()
# Tokens after which a name is a whole operand (not called, indexed or an attribute's owner).
_AFTER_PLAIN_NAME = frozenset({*_FAST_BINARY, *_FAST_COMPARE_START, "and", "or", "if", "else",
                               ")", "]", ",", ":", ""})
_AFTER_NUMBER = _AFTER_PLAIN_NAME - {"**"}  # a signed number is the sign's whole operand


class _Fallback(Exception):
    """The fast parser does not take this text; the AST compiler will."""


def _number(token: str) -> int | float:
    """A number token's value, as Python's parser gives it."""
    if not token.isdigit():
        return float(token)
    if token[0] == "0" and token.strip("0"):
        raise _Fallback  # ``0123``: Python refuses leading zeros (``00`` is 0)
    return int(token)


class _FastParser:
    """One expression's tokens as a stack: ``toks[-1]`` is the next, "" the end."""

    __slots__ = ("text", "tokens", "toks", "count", "names", "groups", "starts", "name")

    def __init__(self, text: str, tokens: list[str]) -> None:
        self.text = text
        self.tokens = tokens
        self.count = len(tokens)
        self.toks = ["", ""]  # two ends, so one token of lookahead never runs out
        self.toks += reversed(tokens)  # a stack: toks[-1] is the next token
        self.names: set[str] = set()
        self.groups: dict[int, int] | None = None  # '(' -> ')' (places) of a parenthesised expression
        self.starts: list[int] = []  # where tokens start, found as far as segments need
        # The last bare name read: when an operand comes back as an itemgetter, it is
        # this name's (nothing else is read between the two), so no __reduce__ is due.
        self.name = ""

    def segment(self, first: int, last: int) -> str:
        """The text of tokens first..last (places counted from the end of the stack, as
        ``len(toks)`` was before each was taken): what runtime errors call a value."""
        first, last = self.count + 2 - first, self.count + 2 - last
        text, tokens, starts = self.text, self.tokens, self.starts
        while len(starts) <= last:  # only blanks lie between one token and the next
            known = len(starts)
            after = starts[-1] + len(tokens[known - 1]) if known else 0
            starts.append(text.find(tokens[known], after))
        return text[starts[first]:starts[last] + len(tokens[last])]

    def top(self) -> _Compiled:
        # with no token of a condition, a boolean, a comparison or a negation anywhere,
        # expression() is arithmetic(0) three calls down: go there straight
        value = self.arithmetic(0) if _NOT_ARITHMETIC.isdisjoint(self.tokens) else self.expression()
        toks = self.toks
        if toks[-1] == ",":  # ``a, b``: a tuple
            items = [value]
            while toks[-1] == ",":
                toks.pop()
                if toks[-1] == "":
                    break
                items.append(self.expression())
            value = _build_tuple(items)
        if toks[-1] != "":
            raise _Fallback
        return value

    def expression(self) -> _Compiled:
        body = self.disjunction()
        toks = self.toks
        if toks[-1] != "if":
            return body
        toks.pop()
        test = self.disjunction()
        if toks.pop() != "else":
            raise _Fallback
        return _build_ifexp(test, body, self.expression())

    def disjunction(self) -> _Compiled:
        """``a or b and c``: an ``or`` of ``and`` of inversions, each flat as ast has them."""
        toks = self.toks
        alternatives: list[_Compiled] = []
        while True:
            value = self.inversion()
            if toks[-1] == "and":
                values = [value]
                while toks[-1] == "and":
                    toks.pop()
                    values.append(self.inversion())
                value = _build_boolop(True, values)
            if toks[-1] != "or":
                break
            toks.pop()
            alternatives.append(value)
        if not alternatives:
            return value
        alternatives.append(value)
        return _build_boolop(False, alternatives)

    def inversion(self) -> _Compiled:
        """``not a``, or a comparison (chained: ``a < b <= c``), or one operand."""
        toks = self.toks
        if toks[-1] == "not":
            toks.pop()
            return _build_unary(operator.not_, self.inversion())
        left = self.arithmetic(0)
        if toks[-1] not in _FAST_COMPARE_START:
            return left
        key = self.name
        op_types: list[type[ast.cmpop]] = []
        operands = [left]
        while True:
            token = toks[-1]
            op_type = _FAST_COMPARE.get(token)
            if op_type is not None:
                toks.pop()
            elif token == "not" and toks[-2] == "in":
                op_type = ast.NotIn
                del toks[-2:]
            elif token == "is":
                toks.pop()
                if toks[-1] == "not":
                    op_type = ast.IsNot
                    toks.pop()
                else:
                    op_type = ast.Is
            else:
                break
            op_types.append(op_type)
            operands.append(self.arithmetic(0))
        if not op_types:
            return left
        return _build_compare(op_types, operands, key)

    def arithmetic(self, floor: int) -> _Compiled:
        """Signs and binary operators binding tighter than ``floor`` (precedence climbing)."""
        toks = self.toks
        token = toks[-1]
        left: _Compiled
        if token == "-" or token == "+":
            toks.pop()
            sign = _FAST_UNARY[token]
            if toks[-1][:1].isdigit() and toks[-2] in _AFTER_NUMBER:  # ``-5``, not ``-5 ** 2``
                number = toks.pop()  # what folding gives, sooner (an int as _number reads it, inline)
                left = _Const(sign(int(number) if number.isdigit() and (number[0] != "0" or len(number) == 1)
                                   else _number(number)))
            else:
                operand = self.arithmetic(_UNARY_POWER)
                if type(operand) is _Const and type(operand.value) in (int, float):
                    left = _Const(sign(operand.value))
                else:
                    left = _build_unary(sign, operand)
        elif toks[-2] in _AFTER_PLAIN_NAME:
            # the commonest operands, a name or a number: what primary() would do, without its frame
            head = token[:1]
            if head.isdigit():
                toks.pop()  # an int without a leading zero as _number reads it, inline
                left = _Const(int(token) if token.isdigit() and (head != "0" or len(token) == 1) else _number(token))
            elif head.isalpha() and _PLAIN_NAMES[token]:
                toks.pop()
                token = sys.intern(token)  # as ast's names are: a dict finds the key by identity
                self.names.add(token)
                self.name = token
                left = operator.itemgetter(token)
            else:
                left = self.primary()
        else:
            left = self.primary()
        key = self.name
        while True:
            binary = _FAST_BINARY.get(toks[-1])
            if binary is None or binary[0] <= floor:
                return left
            power, op_type = binary
            if op_type is ast.Mod and type(left) is _Const and isinstance(left.value, str):
                raise _Fallback  # refused string formatting
            toks.pop()
            right = self.arithmetic(power - 1 if op_type is ast.Pow else power)
            if (type(left) is _Const and type(right) is _Const and type(left.value) in (int, float)
                    and type(right.value) in (int, float)):
                try:  # ``N + 1000000``: folded, as _build_binop would, without its closures
                    left = _Const(_BINARY_OPS[op_type](left.value, right.value))
                    continue
                except _Refusal:
                    raise
                except Exception:  # noqa: BLE001 - ``1 / 0``: left to fail when evaluated
                    pass
            left = _build_binop(op_type, left, right, key)

    def primary(self) -> _Compiled:
        toks = self.toks
        first = len(toks)  # the token's place, counted from the end
        token = toks.pop()
        head = token[:1]
        value: _Compiled
        if head.isalpha() or head == "_":
            if token in _KEYWORDS:
                if token not in _PYTHON_CONSTANTS:
                    raise _Fallback
                value = _Const(_PYTHON_CONSTANTS[token])
            elif head == "_":
                raise _Fallback  # private name
            elif toks[-1] == "(":
                value = self.call(token)
            elif token in _NAMED_CONSTANTS:
                value = _Const(_NAMED_CONSTANTS[token])
            else:
                token = sys.intern(token)
                self.names.add(token)
                self.name = token
                value = operator.itemgetter(token)
        elif head.isdigit():
            value = _Const(_number(token))
        elif head == "'" or head == '"':
            value = _Const(token[1:-1])
        elif token == "(":
            value = self.parenthesised(first)
        elif token == "[":
            value = _build_list(self.items("]"))
        else:
            raise _Fallback
        if toks[-1] != "." and toks[-1] != "[":
            if toks[-1] == "(":
                raise _Fallback  # calling something that is not a function's name
            return value
        # The value's own text, as AST positions give it: without its enclosing brackets.
        start, last = first, len(toks) + 1
        groups = self.groups
        if groups is not None:
            while groups.get(start) == last:
                start -= 1
                last += 1
        while True:
            token = toks[-1]
            if token == ".":
                attr = toks[-2]
                if not attr[:1].isalpha() or attr in _KEYWORDS:  # '_' (private) is not alpha
                    raise _Fallback
                what = self.segment(start, last)
                del toks[-2:]
                value = _build_attribute(value, sys.intern(attr), what)
            elif token == "[":
                what = self.segment(start, last)
                toks.pop()
                value = self.subscript(value, what)
            elif token == "(":
                raise _Fallback
            else:
                return value
            start, last = first, len(toks) + 1  # ``(a).b`` starts at its '('

    def call(self, name: str) -> _Compiled:
        if name not in ALLOWED_FUNCTIONS:
            raise _Fallback
        self.toks.pop()  # '('
        args = self.items(")")
        least, most, _ = _ARITY[name]
        if len(args) < least or (most is not None and len(args) > most):
            raise _Fallback
        return _build_call(name, args)

    def items(self, closing: str) -> list[_Compiled]:
        """``a, b,`` up to ``closing``, which is consumed (the opening bracket was)."""
        toks = self.toks
        items: list[_Compiled] = []
        while toks[-1] != closing:
            items.append(self.expression())
            token = toks[-1]
            if token == ",":
                toks.pop()
            elif token != closing:
                raise _Fallback
        toks.pop()
        return items

    def parenthesised(self, first: int) -> _Compiled:
        """``(a)`` (the expression itself), ``()``, ``(a,)``, ``(a, b)`` (tuples); '(' consumed."""
        toks = self.toks
        if toks[-1] == ")":
            toks.pop()
            return _build_tuple([])
        inner = self.expression()
        if toks[-1] == ")":
            if self.groups is None:
                self.groups = {}
            self.groups[first] = len(toks)
            toks.pop()
            return inner
        if toks.pop() != ",":
            raise _Fallback
        return _build_tuple([inner, *self.items(")")])

    def subscript(self, container: _Compiled, what: str) -> _Compiled:
        """``[i]`` or ``[lower:upper:step]`` after ``container`` ('[' consumed)."""
        toks = self.toks
        lower = upper = step = None
        if toks[-1] != ":":
            lower = self.expression()
            if toks[-1] == "]":
                toks.pop()
                return _build_index(container, lower, what)
            if toks[-1] != ":":
                raise _Fallback  # ``x[a, b]`` and the like
        toks.pop()
        if toks[-1] != ":" and toks[-1] != "]":
            upper = self.expression()
        if toks[-1] == ":":
            toks.pop()
            if toks[-1] != "]":
                step = self.expression()
        if toks.pop() != "]":
            raise _Fallback
        return _build_slice(container, lower, upper, step)


def _compile_fast(text: str) -> tuple[Evaluator, set[str]] | None:
    """``text``'s evaluator and names, or None for the AST compiler to compile it."""
    if not text.isascii():  # (then a character is a byte: ast's columns are ours)
        return None
    body = text.rstrip(" \t")
    tokens = _FAST_TOKEN.findall(body)
    if len(tokens) > _FAST_MAX_TOKENS:
        return None  # too many to skip the size checks
    joined = "".join(tokens)
    # Tokens and the blanks between them cover the text: only blanks were skipped.
    if len(joined) + body.count(" ") - joined.count(" ") + body.count("\t") - joined.count("\t") != len(body):
        return None
    parser = _FastParser(body, tokens)
    try:
        value = parser.top()
    except Exception:  # noqa: BLE001 - _Fallback, a _Refusal, RecursionError, int() of 5,000 digits...
        return None
    return _as_fn(value), parser.names


# --- public API ------------------------------------------------------------------

def _merge(
    env: Mapping[str, Any], local: Mapping[str, Any], names: tuple[str, ...]
) -> dict[str, Any]:
    """``local`` plus the names read from ``env``: costs O(names), not O(len(env)).

    A name in neither stays missing, so it fails only if it is actually read.
    """
    merged = dict(local)
    for name in names:
        if name not in merged and name in env:
            merged[name] = env[name]
    return merged


def _describe(exc: Exception) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class Expression:
    """A compiled expression: evaluate it on every tick against the blackboard."""

    __slots__ = ("source", "names", "is_constant", "_fn", "_names")

    def __init__(self, source: str, fn: Evaluator, names: frozenset[str]) -> None:
        self.source = source
        self.names = names  # free top-level names read, e.g. {"msg", "attempts"}
        self.is_constant = not names
        self._fn = fn
        self._names = tuple(names)

    def evaluate(self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None) -> Any:
        """Names resolve in ``local`` first (e.g. ``{"msg": m}``), then in ``env``."""
        try:
            if local:
                env = local if self.names <= local.keys() else _merge(env, local, self._names)
            return self._fn(env)
        except Exception as exc:  # noqa: BLE001 - every failure becomes an EvaluationError
            raise self._error(exc) from (None if isinstance(exc, _Fault) else exc)

    def holds(self, env: Mapping[str, Any], local: Mapping[str, Any] | None = None) -> bool:
        """Whether the expression is true (the hot path of check, guard and conditions).

        A value without a truth value (a numpy array from a fixed-size message field,
        say) is an EvaluationError too, never a crash.
        """
        try:
            if local:
                env = local if self.names <= local.keys() else _merge(env, local, self._names)
            value = self._fn(env)
            return value if value is True or value is False else bool(value)
        except Exception as exc:  # noqa: BLE001
            raise self._error(exc) from (None if isinstance(exc, _Fault) else exc)

    @property
    def compiled(self) -> Evaluator:
        """The bare evaluator, for the hottest loops (check, set): call it with the
        blackboard's dict and turn what it raises into an error with :meth:`failure`."""
        return self._fn

    def failure(self, exc: Exception) -> EvaluationError:
        """The EvaluationError that evaluate() and holds() raise for ``exc`` from :attr:`compiled`."""
        error = self._error(exc)
        error.__cause__ = None if isinstance(exc, _Fault) else exc
        error.__suppress_context__ = True
        return error

    def _error(self, exc: Exception) -> EvaluationError:
        if isinstance(exc, _Fault):
            return EvaluationError(exc.message, self.source)
        if isinstance(exc, KeyError):  # names are bare itemgetters; other lookups raise _Fault
            name = exc.args[0] if len(exc.args) == 1 else None
            if isinstance(name, str) and name in self.names:
                return EvaluationError(f"name {name!r} is not defined", self.source)
        if isinstance(exc, ValueError) and "truth value" in str(exc):
            return EvaluationError(f"its value is neither true nor false: {exc}", self.source)
        return EvaluationError(_describe(exc), self.source)

    def __repr__(self) -> str:
        return f"Expression({self.source!r})"


#: Compiled expressions by their text. A tree repeats its conditions (``battery < 0.2``
#: on many nodes) and a reload compiles them all again; an Expression keeps no state,
#: so one serves every node that writes the same text. Refused texts are not kept.
_COMPILED: dict[str, Expression] = {}
_COMPILED_MAX = 4096
_COMPILED_MAX_LENGTH = 200  # longer texts are rarely repeated; this bounds the memory


def compile_expression(source: str) -> Expression:
    """Parse, check and compile ``source``; raises only :class:`ExpressionError`."""
    if not isinstance(source, str):
        raise ExpressionError(
            f"an expression must be a string, not {type(source).__name__}", repr(source)
        )
    compiled = _COMPILED.get(source)
    if compiled is not None:
        return compiled
    if len(source) > MAX_SOURCE_LENGTH:  # before ast.parse, which is the costly part
        raise ExpressionError(
            f"expression is too long ({len(source)} characters, limit {MAX_SOURCE_LENGTH})",
            source,
        )
    problem = None if source.isascii() else text_problem(source)
    if problem is not None:
        column = next(i for i, char in enumerate(source) if text_problem(char))
        raise ExpressionError(f"expression {problem}", source, column)
    text = source.lstrip()  # ast.parse refuses leading indentation
    if not text:  # (only blanks: lstrip left nothing)
        raise ExpressionError("expression is empty", source)
    fast = _compile_fast(text)
    if fast is not None:
        fn, names = fast
    else:
        compiler = _Compiler(source, text, len(source) - len(text))
        compiler.check_brackets()
        root = compiler.parse()
        compiler.check_size(root)
        fn, names = _as_fn(compiler.visit(root)), compiler.names
    compiled = Expression(source, fn, frozenset(names))
    if len(source) <= _COMPILED_MAX_LENGTH:
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.clear()
        _COMPILED[source] = compiled
    return compiled
