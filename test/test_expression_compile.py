"""Differential tests of the expression compiler's fast parser (bt_ros.expressions).

Most expressions are parsed by ``_compile_fast`` (a recursive-descent parser over the
plain part of the language); everything else, and every error, goes through ``ast.parse``
and the AST compiler. The fast parser must never change what an expression means or
which error it gets, so seeded random texts, valid and not, are compiled:

- both ways in this process (the fast parser switched off for the second), comparing
  errors, names, the closures built (their code and what they hold) and the values or
  errors of evaluating them on random blackboards;
- and against ``fixtures/expr_compile_old.json``: what the compiler before the fast
  parser (commit d0e316d) gave for a fixed list of texts on fixed blackboards, recorded
  once with ``python test/test_expression_compile.py --record OLD_CHECKOUT``.
"""
from __future__ import annotations

import json
import math
import operator
import os
import random
import re
import sys
from types import FunctionType, SimpleNamespace
from typing import Any

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURE = os.path.join(HERE, "fixtures", "expr_compile_old.json")

if __name__ != "__main__":
    from bt_ros import expressions
    from bt_ros.expressions import EvaluationError, ExpressionError, compile_expression


# --- random texts ----------------------------------------------------------------

# (good, rare bad) choices: a bad one is usually an error (or the AST compiler's to take)
NAMES = (["x", "y", "n", "s", "items", "msg", "d", "flag", "none", "zz", "len", "match",
          "true", "false", "null", "True", "False", "None", "if1", "r", "f"], ["_p", "lambda", "abs"])
NUMBERS = (["0", "00", "1", "7", "2", "3", "10", "255", "1.5", "0.25", "1e3", "2E-2", "1.5e2",
            "09.5", "4" * 30, "1e400", "007e1"], ["0123", "1_000", "0x1f", "1j", "1.", ".5"])
STRINGS = (["'a'", '"b c"', "''", '"it\'s"', "'(('", "'%d'", '"[x]"'],
           ["'\\n'", "f'x'", "b'y'", "'\u00e9'", "'''t'''", "'a''b'"])
BINARY = (["+", "-", "*", "/", "//", "%", "**"], ["@", "&", "|", "^", "<<", ">>"])
COMPARE = (["<", ">", "<=", ">=", "==", "!=", "in", "not in", "is", "is not"], ["<>", "=", "=>"])
ATTRS = (["pose", "position", "x", "data", "a", "b", "true", "match", "real"], ["_y", "if", "upper"])
FUNCS = (["len", "abs", "min", "max", "round"], ["foo", "Len"])
JUNK = list("()[]{},.:;!?@#$`~\\'\" \t\n=+-*/%<>&|^") + ["\u00e9", "\x00", "0", "x", "_"]


def pick(rng: random.Random, choices: tuple[list[str], list[str]]) -> str:
    good, bad = choices
    return rng.choice(bad if rng.random() < 0.04 else good)


def _blank(rng: random.Random) -> str:
    return rng.choice(["", " ", " ", " ", "  ", "\t", "\n"] if rng.random() < 0.1 else ["", " ", " "])


def gen(rng: random.Random, depth: int = 0) -> str:
    """One random expression text, mostly valid, of the forms tree files use and more."""
    b = _blank(rng)
    if depth > 2 or rng.random() < 0.35:
        kind = rng.random()
        if kind < 0.5:
            return pick(rng, NAMES)
        if kind < 0.8:
            return pick(rng, NUMBERS)
        return pick(rng, STRINGS)
    form = rng.randrange(13)
    sub = lambda: gen(rng, depth + 1)  # noqa: E731
    if form == 0:
        text = sub()
        for _ in range(rng.randint(1, 3)):
            text += f"{b}{pick(rng, BINARY)}{b}{sub()}"
        return text
    if form == 1:
        return f"{rng.choice(['-', '+', 'not ', '- -', '-' if rng.random() < 0.9 else '~'])}{sub()}"
    if form == 2:
        parts = [sub()]
        for _ in range(rng.randint(1, 3)):
            parts += [pick(rng, COMPARE), sub()]
        return f"{b} ".join(parts)
    if form == 3:
        return f" {rng.choice(['and', 'or'])} ".join(sub() for _ in range(rng.randint(2, 4)))
    if form == 4:
        return f"{sub()} if {sub()} else {sub()}"
    if form == 5:
        args = [sub() for _ in range(rng.randint(0, 3))]
        if rng.random() < 0.1:
            args.append(rng.choice(["*x", "k=1", "**d", "x for x in y"]))
        tail = "," if args and rng.random() < 0.1 else ""
        return f"{pick(rng, FUNCS)}{b}({', '.join(args)}{tail})"
    if form == 6:
        return f"{sub()}{b}.{b}{pick(rng, ATTRS)}"
    if form == 7:
        return f"{sub()}[{sub()}]"
    if form == 8:
        parts = [rng.choice(["", sub()]) for _ in range(rng.randint(2, 3))]
        return f"{sub()}[{':'.join(parts)}]"
    if form == 9:
        return f"({b}{sub()}{b})"
    if form == 10:
        items = [sub() for _ in range(rng.randint(0, 3))]
        tail = "," if len(items) == 1 or (items and rng.random() < 0.2) else ""
        return f"({', '.join(items)}{tail})" if rng.random() < 0.6 else ", ".join(items) + tail
    if form == 11:
        items = [sub() for _ in range(rng.randint(0, 3))]
        return f"[{', '.join(items)}]" if rng.random() < 0.8 else "{" + ", ".join(items) + "}"
    return f"{pick(rng, NAMES)}.{pick(rng, ATTRS)}.{pick(rng, ATTRS)} {rng.choice(COMPARE[0][:6])} {pick(rng, NUMBERS)}"


def mutate(rng: random.Random, text: str) -> str:
    """Insert, delete or double a character: most results are invalid."""
    at = rng.randrange(len(text) + 1)
    kind = rng.randrange(3)
    if kind == 0 or not text:
        return text[:at] + rng.choice(JUNK) + text[at:]
    at = min(at, len(text) - 1)
    if kind == 1:
        return text[:at] + text[at + 1:]
    return text[:at] + text[at] + text[at:]


def texts(seed: int, count: int) -> list[str]:
    rng = random.Random(seed)
    found = []
    for _ in range(count):
        text = gen(rng)
        if rng.random() < 0.25:
            text = mutate(rng, text)
        if rng.random() < 0.05:
            text = rng.choice([" ", "\t", "  "]) + text + rng.choice(["", " ", "\n", "\t"])
        found.append(text)
    return found


# --- blackboards -----------------------------------------------------------------

def _message(x: float) -> SimpleNamespace:
    return SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x)), data=[1, 2], real=0)


def fixed_boards() -> list[dict[str, Any]]:
    """The fixture's blackboards (part of its meaning: do not change them)."""
    return [
        {"x": 3, "y": 2.5, "n": 0, "s": "abc", "items": [1, 2, 3], "msg": _message(1.5),
         "d": {"a": 1, "b": [4]}, "flag": True, "none": None, "r": 2, "f": 0.5},
        {"x": -1, "y": 0, "n": 7, "s": "", "items": [], "msg": {"pose": {"x": 2}},
         "d": {}, "flag": False, "none": None, "match": 1, "if1": 2},
        {"x": "t", "y": [0], "items": (5, 6), "s": "x[y]", "d": {"a": "a", "b": 2.0}, "n": 2**70},
    ]


def random_board(rng: random.Random) -> dict[str, Any]:
    values = [0, 1, -2, 3, 2.5, -0.0, 1e300, 2**65, "", "ab", "x[1]", True, False, None,
              [], [1, 2], (3, 4), {"a": 1}, {"b": [2]}, _message(rng.random()), [[1], [2, 3]]]
    names = [name for name in NAMES[0] if name not in ("True", "False", "None")]
    return {name: rng.choice(values) for name in names if rng.random() < 0.85}


# --- observable behaviour ----------------------------------------------------------

def canonical(value: Any, depth: int = 0) -> str:
    """repr() with sets in sorted order: their order follows str hashes, which differ
    from one process to the next."""
    if depth > 20:
        return "..."
    if isinstance(value, (set, frozenset)):
        return type(value).__name__ + "{" + ", ".join(sorted(canonical(item, depth + 1) for item in value)) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(canonical(item, depth + 1) for item in value) + "]"
    if isinstance(value, tuple):
        return "(" + ", ".join(canonical(item, depth + 1) for item in value) + ("," if len(value) == 1 else "") + ")"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{canonical(k, depth + 1)}: {canonical(v, depth + 1)}" for k, v in value.items()) + "}"
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return repr(value)


def described(value: Any) -> str:
    text = re.sub(r" at 0x[0-9a-f]+", " at 0x...", canonical(value))  # ``'a'.upper``
    return f"{type(value).__name__}:{text[:300]}"


def outcome(text: str, boards: list[dict[str, Any]]) -> dict[str, Any]:
    """What compiling ``text`` and evaluating it on ``boards`` gives, as plain data (the
    expression as error messages quote it is written ``<src>``, to keep the fixture small)."""
    quoted = repr(text if len(text) <= 200 else text[:200] + "...")
    try:
        expr = compile_expression(text)
    except ExpressionError as exc:
        return {"text": text, "error": str(exc).replace(quoted, "<src>"), "column": exc.column}
    results = []
    for board in boards:
        try:
            results.append(described(expr.evaluate(board)))
        except EvaluationError as exc:
            results.append("error:" + str(exc).replace(quoted, "<src>"))
    return {"text": text, "names": sorted(expr.names), "constant": expr.is_constant, "results": results}


def shape(obj: Any, depth: int = 0) -> Any:
    """The closures an expression is made of: each function's code and what it holds."""
    if depth > 60:
        return "..."
    if isinstance(obj, FunctionType):
        cells = []
        for cell in obj.__closure__ or ():
            try:
                cells.append(shape(cell.cell_contents, depth + 1))
            except ValueError:  # an empty cell
                cells.append("<empty>")
        return (obj.__code__.co_qualname, obj.__code__.co_firstlineno, tuple(cells))
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(shape(item, depth + 1) for item in obj))
    if isinstance(obj, operator.itemgetter):
        return repr(obj)
    return (type(obj).__name__, repr(obj)[:200])


def general_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(expressions, "_compile_fast", lambda text: None)
    expressions._COMPILED.clear()


# --- tests -------------------------------------------------------------------------

def test_fast_parser_takes_the_common_forms() -> None:
    """The point of it: tree expressions are parsed without ast (None means ast's turn)."""
    taken = ["x + 5 - 5", "x >= -5 and x < 5 + 1000000", "msg.pose.position.x > 1.5 and not done",
             "len(path.poses) > 0", "mode == 'idle' or mode in ['a', \"b\"]", "items[-1] if items else 0",
             "a < b <= c", "x is not None", "s[1:]", "round(v * 100, 2) >= 0.5", "(a, b)", "-2 ** 2",
             "y not in d.keys_", "abs(x - y) // 2 % 3"]
    for text in taken:
        assert expressions._compile_fast(text) is not None, text
    refused = ["x @ y", "'%d' % x", "_x", "x._y", "0123", "1_000", "f'x'", "'\\n'", "x.y()",
               "len()", "foo(x)", "{1: 2}", "x[1, 2]", "lambda: 1", "x\n+ 1", "(x for x in y)",
               "x if y", "a <> b", "'\u00e9'", "x = 1", "1if x else 2", "1.real"]
    for text in refused:
        assert expressions._compile_fast(text) is None, text


def test_fast_and_general_paths_agree_on_random_texts(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(20261215)
    corpus = texts(11, 5000)
    boards = [random_board(rng) for _ in range(4)]
    expressions._COMPILED.clear()
    fast_results, fast_shapes, taken = [], [], 0
    for text in corpus:
        fast_results.append(outcome(text, boards))
        try:
            fast_shapes.append(shape(compile_expression(text).compiled))
        except ExpressionError:
            fast_shapes.append(None)
        taken += expressions._compile_fast(text.lstrip()) is not None
    general_only(monkeypatch)
    valid = 0
    for text, fast, fast_shape in zip(corpus, fast_results, fast_shapes):
        general = outcome(text, boards)
        assert fast == general, text
        if fast_shape is not None:
            valid += 1
            assert fast_shape == shape(compile_expression(text).compiled), text
    # the generator must reach both sides, or this test proves little
    assert taken > 1500 and valid > 1500 and len(corpus) - valid > 1000, (taken, valid)


def test_results_match_the_compiler_before_the_fast_parser() -> None:
    with open(FIXTURE, encoding="utf-8") as stream:
        recorded = json.load(stream)
    assert recorded["commit"] == "d0e316d" and len(recorded["cases"]) >= 900
    expressions._COMPILED.clear()
    boards = fixed_boards()
    errors = 0
    for case in recorded["cases"]:
        assert outcome(case["text"], boards) == case, case["text"]
        errors += "error" in case
    assert 200 < errors < len(recorded["cases"]) - 200


@pytest.mark.parametrize("text, expected", [
    # precedence and associativity, checked by hand (and all taken by the fast parser)
    ("2 ** 3 ** 2", 512), ("a ** b ** c", 512), ("-2 ** 2", -4), ("-a ** c", -4), ("2 ** -1", 0.5),
    ("a ** -c * 4", 1.0), ("10 - 2 - 3", 5), ("x - c - a", 6), ("x // c // 2", 2), ("2 * 3 % 4", 2),
    ("x % 4 * 2", 4), ("a + b * c", 8), ("(a + b) * c", 10), ("- - a", 2), ("+-a", -2),
    ("not a == b", True), ("not x in [1, 10]", False), ("x not in [1, 10]", False),
    ("a < b < c", False), ("a < b > c", True), ("a if not b else c", 2), ("0 or a and b", 3),
    ("x if a > c else b if a else c", 3), ("a, b", (2, 3)), ("[a, b][-1]", 3), ("(a,)", (2,)),
    ("s[1:][::-1]", "cb"), ("s[:-1]", "ab"), ("s[::2]", "ac"), ("abs(-x) // 3", 3), ("min(a, b, c)", 2),
    ("round(7 / c, 1)", 3.5), ("len(s) is 3", True), ("none is not None", False),
    ("1e3 + 00 + 09.5 + 2E-1", 1009.7), ("x - 1 + 1 == x", True), ("a * 2 ** 2", 8),
])
def test_precedence_by_hand(text: str, expected: Any) -> None:
    board = {"a": 2, "b": 3, "c": 2, "x": 10, "s": "abc", "none": None}
    assert expressions._compile_fast(text) is not None, text
    value = compile_expression(text).evaluate(board)
    assert value == expected and type(value) is type(expected), text


@pytest.mark.parametrize("text, message, column", [
    # next to what the fast parser takes: each is refused by the AST compiler, at its place
    ("'%d' % x", "string formatting with '%' is not allowed", 6),
    ("x @ y", "operator '@' is not allowed", 3),
    ("a.b.__class__", "attribute '__class__' is not allowed (names starting with '_' are private)", 5),
    ("x + _y", "name '_y' is not allowed (names starting with '_' are private)", 5),
    ("len(x, y)", "len() takes 1 argument, 2 given", 1),
    ("msg.pose.get(1)", "calling method 'get' is not allowed (only abs, len, max, min, round can be called)", 10),
    ("lenn(x) > 1", "unknown function 'lenn'; did you mean 'len'? (allowed: abs, len, max, min, round)", 1),
    ("x > 1 and 'a' * 2000000", "repetition would create 2000000 items (limit 10000)", 15),
    ("  2 ** 5000 > x", "power would exceed 4096 bits", 5),
    ("x < 0123", "syntax error: leading zeros in decimal integer literals are not permitted; "
                 "use an 0o prefix for octal integers", 5),
    ("x == 1j", "complex number is not allowed", 6),
    ("(x, b'y')", "bytes literal is not allowed", 5),
    ("x if y", "syntax error: expected 'else' after 'if' expression", 1),
    ("a <> b", "syntax error: invalid syntax", 3),
    ("~x", "operator '~' is not allowed", 1),
    ("[x for x in y]", "list comprehension is not allowed", 1),
])
def test_error_columns_next_to_the_fast_forms(text: str, message: str, column: int) -> None:
    expressions._COMPILED.clear()
    with pytest.raises(ExpressionError) as caught:
        compile_expression(text)
    assert caught.value.message == message
    assert caught.value.column is not None and caught.value.column + 1 == column


def test_names_are_interned_as_ast_makes_them() -> None:
    """A blackboard lookup by an interned key is found by identity: the fast parser's
    names and attributes must be interned like ast's, or every tick pays a compare."""
    text = "battery_level < 0.25 and msg.pose_x.value_x > limit_y + 1"
    assert expressions._compile_fast(text) is not None
    expressions._COMPILED.clear()
    expr = compile_expression(text)
    assert expr.names == {"battery_level", "msg", "limit_y"}
    held: list[str] = []

    def walk(obj: Any) -> None:  # the keys and attribute names the closures look up
        if isinstance(obj, FunctionType):
            for var, cell in zip(obj.__code__.co_freevars, obj.__closure__ or ()):
                if var in ("key", "attr"):
                    held.append(cell.cell_contents)
                walk(cell.cell_contents)
        elif isinstance(obj, (list, tuple)):
            for item in obj:
                walk(item)
        elif isinstance(obj, operator.itemgetter):
            held.append(obj.__reduce__()[1][0])

    walk(expr.compiled)
    assert sorted(held) == ["battery_level", "limit_y", "msg", "pose_x", "value_x"]
    for item in held:
        assert sys.intern(item) is item, item
    for name in expr.names:
        assert sys.intern(name) is name


def test_value_text_in_runtime_errors_is_the_source_of_the_value() -> None:
    """Attribute and index errors name the value as written, without its own brackets."""
    board = {"a": {}, "b": 1, "x": [[1]], "msg": {"pose": {}}}
    cases = {
        "(a).b.c": "no key 'b' in a (it is empty)",
        "( (a) ).b": "no key 'b' in a (it is empty)",
        "msg . pose . q": "no key 'q' in msg . pose (it is empty)",
        "((x))[0][5]": "index 5 out of range for ((x))[0] (length 1)",
        "len(x).y": "len(x) (int) has no attribute 'y'",
        "(x,)[0][0].z": "(x,)[0][0] (list) has no attribute 'z'",
        "x[0:1] [3]": "index 3 out of range for x[0:1] (length 1)",
    }
    for text, message in cases.items():
        assert expressions._compile_fast(text) is not None, text
        with pytest.raises(EvaluationError) as caught:
            compile_expression(text).evaluate(board)
        assert caught.value.message == message, text


# --- recording the fixture (run once, with the old checkout) -------------------------

def _record(checkout: str) -> None:
    import subprocess

    sys.path.insert(0, checkout)
    global EvaluationError, ExpressionError, compile_expression
    from bt_ros.expressions import EvaluationError, ExpressionError, compile_expression  # noqa: F401

    commit = subprocess.run(["git", "-C", checkout, "rev-parse", "--short=7", "HEAD"],
                            capture_output=True, text=True, check=True).stdout.strip()
    corpus = list(dict.fromkeys(texts(7, 1300)))
    boards = fixed_boards()
    cases = [outcome(text, boards) for text in corpus]
    os.makedirs(os.path.dirname(FIXTURE), exist_ok=True)
    with open(FIXTURE, "w", encoding="utf-8") as stream:
        stream.write(json.dumps({"commit": commit})[:-1] + ', "cases": [\n')  # one case a line
        stream.write(",\n".join(json.dumps(case, ensure_ascii=True) for case in cases))
        stream.write("\n]}\n")
    print(f"{len(cases)} cases from {checkout} ({commit}) -> {FIXTURE}")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--record":
        sys.exit("usage: python test/test_expression_compile.py --record OLD_CHECKOUT")
    _record(sys.argv[2])
