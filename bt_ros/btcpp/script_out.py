"""bt_ros expressions -> BehaviorTree.CPP 4.8 scripts (the reverse of :mod:`bt_ros.btcpp.script`).

The export writes ``check``, ``script``, ``precondition`` and ``pre_post`` as BT.CPP's own
``ScriptCondition``, ``Script``, ``Precondition`` and ``_skipIf``/``_onSuccess``/...
attributes when their expressions are in the part of the language both share: names,
numbers, 'strings' (without quotes or backslashes inside), true/false, ``+ - * /``,
comparisons, ``and``/``or``/``not`` and unary minus. Every operation is parenthesized,
because BT.CPP 4.8 reads ``5 - 3 - 1`` right to left and refuses some operator mixes
without parentheses. Anything else (calls, attributes, subscripts, ``%``, chained
comparisons, ``in``...) gives None and the node is written as a ``BtRos*`` node.

Each translation is checked by translating it back with :mod:`bt_ros.btcpp.script`
(what the importer does): unless the result parses to the same expression, None.
"""
from __future__ import annotations

import ast
import math
import re
from typing import Any

__all__ = ["condition_script", "steps_script"]

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_CONSTANT_NAMES = {"true": True, "false": False, "True": True, "False": False}
_INT64 = 2**63
MAX_LENGTH = 2000


def _operand(node: ast.AST) -> str | None:
    """A sub-expression, in parentheses unless it is a name or a constant."""
    text = _emit(node)
    if text is None or isinstance(node, (ast.Name, ast.Constant)):
        return text
    return f"({text})"


def _emit(node: ast.AST) -> str | None:
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, int):
            return str(value) if -_INT64 <= value < _INT64 else None
        if isinstance(value, float):
            return repr(value) if math.isfinite(value) else None
        if isinstance(value, str):
            return f"'{value}'" if "'" not in value and "\\" not in value else None
        return None
    if isinstance(node, ast.Name):
        if node.id in _CONSTANT_NAMES:
            return "true" if _CONSTANT_NAMES[node.id] else "false"
        return node.id if _NAME.match(node.id) and node.id not in ("null", "None") else None
    if isinstance(node, ast.UnaryOp):
        inner = _operand(node.operand)
        if inner is None:
            return None
        if isinstance(node.op, ast.Not):
            return f"!{inner}"
        if isinstance(node.op, ast.USub):
            return f"-{inner}"
        return None
    if isinstance(node, ast.BinOp):
        op = _BINARY.get(type(node.op))
        left, right = _operand(node.left), _operand(node.right)
        if op is None or left is None or right is None:
            return None
        return f"{left} {op} {right}"
    if isinstance(node, ast.BoolOp):
        op = "&&" if isinstance(node.op, ast.And) else "||"
        parts = [_operand(v) for v in node.values]
        if any(p is None for p in parts):
            return None
        out = str(parts[0])
        for i, part in enumerate(parts[1:]):  # left to right, as Python groups them
            out = f"{out if i == 0 else '(' + out + ')'} {op} {part}"
        return out
    if isinstance(node, ast.Compare):
        if len(node.ops) != 1:
            return None
        op = _COMPARE.get(type(node.ops[0]))
        left, right = _operand(node.left), _operand(node.comparators[0])
        if op is None or left is None or right is None:
            return None
        return f"{left} {op} {right}"
    return None


def _parse(expression: str) -> ast.AST | None:
    if len(expression) > MAX_LENGTH:
        return None
    try:
        return ast.parse(expression.strip(), mode="eval").body
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None


def normalized(expression: Any) -> str | None:
    """An expression's meaning as text: its syntax tree, true/false as constants,
    BoolOps nested pairwise (what the importer's translation gives)."""
    tree = _parse(expression) if isinstance(expression, str) else ast.Constant(expression)
    if tree is None:
        return None
    return ast.dump(_Normalize().visit(tree))


class _Normalize(ast.NodeTransformer):
    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in _CONSTANT_NAMES:
            return ast.Constant(_CONSTANT_NAMES[node.id])
        return ast.Name(node.id)

    def visit_BoolOp(self, node: ast.BoolOp) -> ast.AST:
        values = [self.visit(v) for v in node.values]
        out = values[0]
        for value in values[1:]:
            out = ast.BoolOp(type(node.op)(), [out, value])
        return out


def _literal(value: Any) -> str | None:
    return _emit(ast.Constant(value)) if isinstance(value, (bool, int, float, str)) else None


def _existing(tree: ast.AST | None, key: str) -> ast.AST | None:
    """``(key, E)[1]`` (read key, so it must exist, then E) -> E; else None."""
    if (isinstance(tree, ast.Subscript) and isinstance(tree.value, ast.Tuple) and len(tree.value.elts) == 2
            and isinstance(tree.value.elts[0], ast.Name) and tree.value.elts[0].id == key
            and isinstance(tree.slice, ast.Constant) and tree.slice.value == 1 and not isinstance(tree.slice.value, bool)):
        return tree.value.elts[1]
    return None


def condition_script(expression: Any) -> str | None:
    """A bt_ros condition as BT.CPP script text, or None when there is no faithful one."""
    from bt_ros.btcpp.script import ScriptError, translate_condition

    if not isinstance(expression, str):
        return None
    tree = _parse(expression)
    text = _emit(tree) if tree is not None else None
    if text is None:
        return None
    try:
        back = translate_condition(text)
    except ScriptError:
        return None
    return text if normalized(back) == normalized(expression) else None


def steps_script(steps: Any) -> str | None:
    """``[{key: expression or literal}, ...]`` as ``key := ...; ...``, or None."""
    from bt_ros.btcpp.script import ScriptError, translate_script

    if not isinstance(steps, list) or not steps:
        return None
    statements, wanted = [], []
    for step in steps:
        if not isinstance(step, dict) or len(step) != 1:
            return None
        key, value = next(iter(step.items()))
        if not isinstance(key, str) or not _NAME.match(key):
            return None
        operator = ":="
        if isinstance(value, str):
            tree = _parse(value)
            existing = _existing(tree, key)
            if existing is not None:  # BT.CPP's '=' (the key must exist), as the import writes it
                tree, operator = existing, "="
            text = _emit(tree) if tree is not None else None
        else:
            text = _literal(value)
        if text is None:
            return None
        statements.append(f"{key} {operator} {text}")
        wanted.append((key, normalized(value)))
    script = "; ".join(statements)
    try:
        back = translate_script(script)
    except ScriptError:
        return None
    return script if [(k, normalized(e)) for k, e in back] == wanted else None
