"""BehaviorTree.CPP 4.8 scripts (``Script``, ``ScriptCondition``, ``_skipIf``, ...) as bt_ros
expressions.

API (stable; the XML importer calls it):

- ``translate_script(text, enums=None, key=None) -> list[tuple[str, str]]``: the ordered
  ``(blackboard key, bt_ros expression)`` assignments of a ``Script`` / ``_onSuccess``
  body, for the ``script`` kind (each one sees the results of the ones before);
- ``translate_condition(text, enums=None, key=None) -> str``: one bt_ros boolean
  expression, for ``ScriptCondition``, ``Precondition``'s ``if``, ``_skipIf``, ``_while``...;
- both raise :class:`ScriptError` ``(message, offset)``, ``offset`` being the character
  index inside ``text``, so a caller can point at file:line:column of the attribute.

``enums`` maps registered enum names to integers (BT.CPP's ``registerScriptingEnum``);
``key`` maps a BT.CPP blackboard name (``@x`` included) to a bt_ros key (default: the
name without a leading ``@``: a bt_ros tree has one blackboard).

The script is parsed here with BT.CPP 4.8's grammar (precedence, the operator groups
that may not be mixed without parentheses, right-to-left arithmetic chains: 4.8 reads
``5 - 3 - 1`` as ``5 - (3 - 1)``, fixed only in 4.9) and every translated expression is
compiled by :mod:`bt_ros.expressions`, so what this returns always loads. Where the
two languages differ and no faithful translation exists, the script is refused with a
reason (bitwise operators, assignments inside expressions) or the difference is
documented (README, "BehaviorTree.CPP scripts"). Input is untrusted: length, nesting
and statement count are bounded, nothing is evaluated.
"""
from __future__ import annotations

import keyword
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from bt_ros.expressions import MAX_DEPTH, ExpressionError, compile_expression

__all__ = ["MAX_NESTING", "MAX_SCRIPT_LENGTH", "MAX_STATEMENTS", "ScriptError",
           "translate_condition", "translate_script"]

MAX_SCRIPT_LENGTH = 2000
MAX_NESTING = 30
MAX_STATEMENTS = 100
_INT64 = 2**63
_DIGITS = frozenset("0123456789")  # BT.CPP reads ASCII digits only (str.isdigit takes '٣')

_ASSIGN = (":=", "=", "+=", "-=", "*=", "/=")
_COMPARE = ("==", "!=", "<", "<=", ">", ">=")
#: Longest first, so ``:=`` is not read as ``:`` then ``=``.
_OPERATORS = (":=", "==", "!=", "<=", ">=", "&&", "||", "+=", "-=", "*=", "/=", "..",
              "=", "<", ">", "+", "-", "*", "/", "&", "|", "^", "~", "!", "?", ":",
              "(", ")", ";")
#: BT.CPP's operator groups: a comparison's operands use one of them, never two.
_FAMILY = {"-": "arithmetic", "+": "arithmetic", "*": "arithmetic", "/": "arithmetic",
           "..": "string concatenation", "~": "bitwise", "!": "bitwise", "&": "bitwise",
           "|": "bitwise", "^": "bitwise"}
_RESERVED = frozenset({"true", "false", "null", "True", "False", "None"})


class ScriptError(ValueError):
    """A script that cannot be translated; ``offset`` is the character index in it."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message, offset)
        self.message = message
        self.offset = offset

    def __str__(self) -> str:
        return f"{self.message} (at character {self.offset + 1} of the script)"


# --- tokens --------------------------------------------------------------------

@dataclass(frozen=True)
class _Token:
    kind: str  # "num", "str", "name", "op", "end"
    text: str
    offset: int
    value: object = None


def _tokens(text: str) -> list[_Token]:
    out: list[_Token] = []
    i, n = 0, len(text)
    while i < n:
        char = text[i]
        if char in " \t\r\n\f\v":
            i += 1
        elif char == "\\" and text.startswith(("\\\n", "\\\r"), i):
            i += 2
        elif char in _DIGITS:
            out.append(_number(text, i))
            i = out[-1].offset + len(out[-1].text)
        elif char in "'\"":
            end = text.find(char, i + 1)
            if end < 0:
                raise ScriptError("unterminated string (strings have no escapes in BT.CPP scripts)", i)
            body = text[i + 1:end]
            bad = next((j for j, c in enumerate(body) if not c.isascii()), None)
            if bad is not None:
                raise ScriptError("BT.CPP script strings are ASCII only", i + 1 + bad)
            out.append(_Token("str", text[i:end + 1], i, body))
            i = end + 1
        elif char.isalpha() or char in "_@":
            j = i + 1
            while j < n and (text[j].isalnum() or text[j] == "_"):
                j += 1
            out.append(_Token("name", text[i:j], i))
            i = j
        else:
            op = next((o for o in _OPERATORS if text.startswith(o, i)), None)
            if op is None:
                raise ScriptError(f"unexpected character {char!r}", i)
            # BT.CPP: '!' before '=' is '!=', '=' before '=' is '=='; both are in _OPERATORS.
            out.append(_Token("op", op, i))
            i += len(op)
    out.append(_Token("end", "", n))
    return out


def _number(text: str, start: int) -> _Token:
    """Integer (decimal or 0x hex, int64) or real (``1.5``, ``2e3``), as BT.CPP reads them."""
    n = len(text)
    i = start
    if text.startswith(("0x", "0X"), i):
        j = i + 2
        while j < n and text[j] in "0123456789abcdefABCDEF":
            j += 1
        if j == i + 2:
            raise ScriptError("expected a hexadecimal digit", j)
        value: int | float = int(text[i + 2:j], 16)
        kind = "integer"
    else:
        j = i
        while j < n and text[j] in _DIGITS:
            j += 1
        kind = "integer"
        if j + 1 < n and text[j] == "." and text[j + 1] in _DIGITS:
            kind = "double"
            j += 1
            while j < n and text[j] in _DIGITS:
                j += 1
        if j < n and text[j] in "eE":
            k = j + 1
            if k < n and text[k] in "+-":
                k += 1
            if k < n and text[k] in _DIGITS:
                kind = "double"
                j = k
                while j < n and text[j] in _DIGITS:
                    j += 1
        value = float(text[i:j]) if kind == "double" else int(text[i:j])
    if j < n and (text[j] == "." or text[j].isalpha() or text[j] == "_"):
        raise ScriptError(f"invalid suffix on {kind} literal", j)
    if isinstance(value, int) and value >= _INT64:
        raise ScriptError("integer overflow (BT.CPP integers are 64-bit)", start)
    if isinstance(value, float) and not math.isfinite(value):
        raise ScriptError("number out of range", start)
    return _Token("num", text[i:j], start, value)


# --- syntax tree ---------------------------------------------------------------

@dataclass(frozen=True)
class _Node:
    kind: str  # literal, name, unary, binary, compare, logic, if, assign
    offset: int
    value: object = None  # literal value, name, or operator(s)
    parts: tuple[_Node, ...] = ()
    depth: int = 1


def _node(kind: str, offset: int, value: object, parts: tuple[_Node, ...]) -> _Node:
    """An operator node; chains (``a - b - c ...``) nest too, so their depth is bounded
    here (the translation would be refused past it, and walking it must not recurse far)."""
    depth = 1 + max(part.depth for part in parts)
    if depth > MAX_DEPTH:
        raise ScriptError(f"expression is nested too deeply (more than {MAX_DEPTH} levels; "
                          "a long chain of operators nests too)", offset)
    return _Node(kind, offset, value, parts, depth)


class _Parser:
    """Recursive descent over BT.CPP 4.8's script grammar (scripting/operators.hpp)."""

    def __init__(self, text: str) -> None:
        self.tokens = _tokens(text)
        self.at = 0
        self.depth = 0
        #: Per nesting level (an expression, a parenthesis, a '?' branch): the operator
        #: groups used at that level and where each was first used.
        self.families: list[dict[str, int]] = []

    @property
    def tok(self) -> _Token:
        return self.tokens[self.at]

    def take(self) -> _Token:
        token = self.tokens[self.at]
        self.at += 1
        return token

    def is_op(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    def fail(self, message: str, token: _Token | None = None) -> ScriptError:
        return ScriptError(message, (token or self.tok).offset)

    def statements(self) -> list[_Node]:
        if self.tok.kind == "end":
            raise self.fail("empty script")
        out = [self.expression()]
        while self.is_op(";"):
            semicolon = self.take()
            if self.tok.kind == "end":
                raise self.fail("unexpected trailing ';' (BT.CPP refuses it too)", semicolon)
            if len(out) >= MAX_STATEMENTS:
                raise self.fail(f"script has more than {MAX_STATEMENTS} statements")
            out.append(self.expression())
        if self.tok.kind != "end":
            raise self.fail(f"expected ';' or the end of the script, found {self.tok.text!r}")
        return out

    def nest(self) -> None:
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.fail(f"script is nested too deeply (more than {MAX_NESTING} levels)")

    def expression(self) -> _Node:
        self.nest()
        self.families.append({})
        left = self.conditional()
        if self.is_op(*_ASSIGN):
            op = self.take()
            right = self.conditional()
            if self.is_op(*_ASSIGN):
                raise self.fail(f"operator {self.tok.text!r} cannot be chained")
            left = _node("assign", op.offset, op.text, (left, right))
        self.families.pop()
        self.depth -= 1
        return left

    def conditional(self) -> _Node:
        condition = self.logical()
        if not self.is_op("?"):
            return condition
        mark = self.take()
        then = self.expression()
        if not self.is_op(":"):
            raise self.fail("expected ':' of the '?' operator")
        self.take()
        otherwise = self.logical()
        if self.is_op("?"):
            raise self.fail("operator '?' cannot be chained (add parentheses)")
        return _node("if", mark.offset, None, (condition, then, otherwise))

    def logical(self) -> _Node:
        left = self.comparison()
        while self.is_op("&&", "||"):
            op = self.take()
            left = _node("logic", op.offset, op.text, (left, self.comparison()))
        return left

    def comparison(self) -> _Node:
        first = self.group()
        if not self.is_op(*_COMPARE):
            return first
        ops: list[str] = []
        operands = [first]
        while self.is_op(*_COMPARE):
            ops.append(self.take().text)
            operands.append(self.group())
        return _node("compare", first.offset, tuple(ops), tuple(operands))

    # Arithmetic, string concatenation or bitwise operators: one group per nesting
    # level, across its comparisons, '&&', '||' and '?' (BT.CPP's lexy grammar, "operator
    # cannot be mixed with previous operators"); parentheses start a new level.
    def mark(self, token: _Token) -> None:
        families = self.families[-1]
        family = _FAMILY[token.text]
        families.setdefault(family, token.offset)
        if len(families) > 1:
            other = next(f for f in families if f != family)
            raise ScriptError(
                f"{family} operator {token.text!r} cannot be mixed with {other} operators "
                "without parentheses (BT.CPP refuses it too)", token.offset)

    def group(self) -> _Node:
        return self.binary(0)

    # Binding levels (higher binds tighter); the groups never mix, so their relative order
    # does not matter. Arithmetic chains fold to the right as BT.CPP 4.8 evaluates them.
    _LEVELS: tuple[tuple[tuple[str, ...], bool], ...] = (
        (("|", "^"), False), (("&",), False), (("..",), False),
        (("+", "-"), True), (("*", "/"), True),
    )

    def binary(self, level: int) -> _Node:
        if level == len(self._LEVELS):
            return self.unary()
        ops, right_to_left = self._LEVELS[level]
        operands = [self.binary(level + 1)]
        marks: list[_Token] = []
        while self.is_op(*ops):
            token = self.take()
            self.mark(token)
            marks.append(token)
            operands.append(self.binary(level + 1))
        if right_to_left:
            node = operands[-1]
            for token, left in zip(reversed(marks), reversed(operands[:-1])):
                node = _node("binary", token.offset, token.text, (left, node))
            return node
        node = operands[0]
        for token, right in zip(marks, operands[1:]):
            node = _node("binary", token.offset, token.text, (node, right))
        return node

    def unary(self) -> _Node:
        if self.is_op("-", "~", "!"):
            token = self.take()
            self.mark(token)
            self.nest()
            operand = self.unary()
            self.depth -= 1
            return _node("unary", token.offset, token.text, (operand,))
        return self.atom()

    def atom(self) -> _Node:
        token = self.tok
        if token.kind == "op" and token.text == "(":
            self.take()
            inner = self.expression()
            if not self.is_op(")"):
                raise self.fail("expected ')'")
            self.take()
            return inner
        if token.kind == "op" and token.text == "+" and self.tokens[self.at + 1].kind == "num":
            self.take()
            number = self.take()
            return _Node("literal", token.offset, number.value)
        if token.kind in ("num", "str"):
            self.take()
            return _Node("literal", token.offset, token.value)
        if token.kind == "name":
            self.take()
            if token.text in ("true", "false"):
                return _Node("literal", token.offset, token.text == "true")
            return _Node("name", token.offset, token.text)
        raise self.fail("expected operand" + (f", found {token.text!r}" if token.text else " at the end of the script"))


# --- translation ---------------------------------------------------------------

KeyFn = Callable[[str], str]


def _default_key(name: str) -> str:
    return name[1:] if name.startswith("@") else name


class _Translator:
    def __init__(self, enums: Mapping[str, int] | None, key: KeyFn | None) -> None:
        self.enums = dict(enums or {})
        for name, value in self.enums.items():  # the caller's (a library file's): checked once
            if not isinstance(value, int) or isinstance(value, bool) or not -_INT64 <= value < _INT64:
                raise ValueError(f"enum {name!r} must be a 64-bit integer, not {value!r}")
        self.key = key or _default_key

    def name(self, node: _Node) -> str:
        raw = str(node.value)
        mapped = self.key(raw)
        if (not isinstance(mapped, str) or not mapped.isidentifier() or keyword.iskeyword(mapped)
                or mapped.startswith("_") or mapped in _RESERVED):
            raise ScriptError(
                f"blackboard key {raw!r} has no bt_ros form (keys are identifiers, not "
                "starting with '_', not a Python keyword or true/false/null)", node.offset)
        return mapped

    def emit(self, node: _Node) -> str:
        kind = node.kind
        if kind == "literal":
            value = node.value
            if isinstance(value, bool):
                return "true" if value else "false"
            return repr(value)
        if kind == "name":
            if node.value in self.enums:
                return str(self.enums[str(node.value)])
            return self.name(node)
        if kind == "unary":
            op = node.value
            operand = self.emit(node.parts[0])
            if op == "-":
                return f"(-{operand})"
            if op == "!":
                return f"(not {operand})"
            raise ScriptError("bitwise operator '~' has no bt_ros expression form", node.offset)
        if kind == "binary":
            op = str(node.value)
            left, right = node.parts
            if op == "..":
                return f"({self.text(left)} + {self.text(right)})"
            if op in ("&", "|", "^"):
                raise ScriptError(f"bitwise operator {op!r} has no bt_ros expression form", node.offset)
            texts = [_is_text(part) for part in (left, right)]
            if any(texts) and op != "+":  # BT.CPP: "Operation not permitted"; Python repeats text ('3' * 2 is '33')
                raise ScriptError(f"{op!r} needs numbers, not text (BT.CPP refuses it too)", node.offset)
            if any(texts) and not all(texts) and all(part.kind == "literal" for part in (left, right)):
                raise ScriptError("'+' adds text only to text (BT.CPP refuses '3' + 2 too; '..' joins text and "
                                  "numbers)", node.offset)
            return f"({self.emit(left)} {op} {self.emit(right)})"
        if kind == "compare":
            ops = node.value
            assert isinstance(ops, tuple)
            parts = [self.emit(node.parts[0])]
            for symbol, item in zip(ops, node.parts[1:]):
                parts += [str(symbol), self.emit(item)]
            return "(" + " ".join(parts) + ")"
        if kind == "logic":
            word = "and" if node.value == "&&" else "or"
            return f"({self.emit(node.parts[0])} {word} {self.emit(node.parts[1])})"
        if kind == "if":
            condition, then, otherwise = (self.emit(part) for part in node.parts)
            return f"({then} if {condition} else {otherwise})"
        raise ScriptError(
            f"an assignment ({node.value}) inside an expression has no bt_ros form; "
            "write it as its own statement", node.offset)

    def text(self, node: _Node) -> str:
        """An operand of ``..``: literals converted to text as BT.CPP prints them."""
        if node.kind == "literal":
            value = node.value
            if isinstance(value, bool):
                return repr("1" if value else "0")  # BT.CPP's true is the integer 1
            if isinstance(value, float):
                return repr(f"{value:f}")  # std::to_string: 2.500000
            return repr(str(value))
        # A key's value is used as it is: text concatenates, a number fails at run time
        # (bt_ros expressions have no number-to-text conversion; README lists this).
        return self.emit(node)


def _is_text(node: _Node) -> bool:
    """A text literal (what arithmetic other than '+' between texts refuses)."""
    return node.kind == "literal" and isinstance(node.value, str)


def _start(node: _Node) -> int:
    """Where a statement begins (a binary node's own offset is its operator's)."""
    return min([node.offset, *(_start(part) for part in node.parts)])


def _strip(expression: str) -> str:
    """Drop the outermost parentheses when they enclose everything."""
    if not (expression.startswith("(") and expression.endswith(")")):
        return expression
    depth = 0
    for i, char in enumerate(expression):
        depth += char == "("
        depth -= char == ")"
        if depth == 0 and i < len(expression) - 1:
            return expression
    return expression[1:-1]


def _compiled(expression: str, offset: int) -> str:
    """The translation as bt_ros will load it; its own bounds become ScriptErrors."""
    try:
        compile_expression(expression)
    except ExpressionError as exc:
        raise ScriptError(f"the translated expression is refused: {exc.message}", offset) from None
    return expression


#: Parsed scripts by text (or the error parsing gave). A subtree used hundreds of times has
#: the same scripts in every instance: each is parsed once, not once per instance (a tree of
#: 2000 instances of a long script spent the whole load deadline parsing it again).
_PARSED: dict[str, tuple[_Node, ...] | ScriptError] = {}
_PARSED_MAX = 512


def _parse(text: str) -> tuple[_Node, ...]:
    if not isinstance(text, str):
        raise ScriptError(f"a script must be text, not {type(text).__name__}", 0)
    if len(text) > MAX_SCRIPT_LENGTH:
        raise ScriptError(f"script is too long ({len(text)} characters, limit {MAX_SCRIPT_LENGTH})", 0)
    parsed = _PARSED.get(text)
    if parsed is None:
        try:
            parsed = tuple(_Parser(text).statements())
        except ScriptError as exc:
            parsed = exc
        if len(_PARSED) >= _PARSED_MAX:
            _PARSED.clear()
        _PARSED[text] = parsed
    if isinstance(parsed, ScriptError):
        raise ScriptError(parsed.message, parsed.offset)
    return parsed


def translate_script(
    text: str, enums: Mapping[str, int] | None = None, key: KeyFn | None = None
) -> list[tuple[str, str]]:
    """The ordered ``(key, expression)`` assignments of a BT.CPP script.

    ``a := E`` gives ``(a, E)``; ``a = E`` reads ``a`` first, so a missing key fails
    like BT.CPP's "doesn't exist, yet"; ``a += E`` gives ``(a, a + E)``. A statement
    that assigns nothing is refused: bt_ros's ``script`` kind only assigns.
    """
    translator = _Translator(enums, key)
    out: list[tuple[str, str]] = []
    for statement in _parse(text):
        if statement.kind != "assign":
            raise ScriptError(
                "this statement assigns nothing (a script may only assign: key := value)", _start(statement))
        target, value = statement.parts
        if target.kind != "name" or target.value in translator.enums:
            raise ScriptError(
                f"the left side of {statement.value!r} must be a blackboard key", target.offset)
        name = translator.name(target)
        expression = translator.emit(value)
        op = str(statement.value)
        if op == ":=":
            expression = _strip(expression)
        elif op == "=":
            expression = f"({name}, {_strip(expression)})[1]"
        else:
            expression = f"{name} {op[0]} {expression}"
        out.append((name, _compiled(expression, _start(statement))))
    return out


def translate_condition(
    text: str, enums: Mapping[str, int] | None = None, key: KeyFn | None = None
) -> str:
    """One bt_ros expression that holds when the BT.CPP script's result is true."""
    statements = _parse(text)
    if len(statements) > 1:
        raise ScriptError("a condition must be a single expression (no ';')", _start(statements[1]))
    (statement,) = statements
    if statement.kind == "assign":
        raise ScriptError(
            f"a condition cannot assign ({statement.value}); use a Script node before it", statement.offset)
    return _compiled(_strip(_Translator(enums, key).emit(statement)), _start(statement))
