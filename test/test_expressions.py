"""Tests for bt_ros.expressions: the whitelisted expression language of tree files."""
from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, field
from types import MappingProxyType, SimpleNamespace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_ros.expressions import (
    ALLOWED_FUNCTIONS,
    EvaluationError,
    Expression,
    ExpressionError,
    compile_expression,
)


@dataclass
class BatteryState:
    """Stand-in for a ROS message: fields are attributes."""

    percentage: float = 0.5
    voltage: float = 12.0


@dataclass
class Pose:
    x: float = 1.0
    y: float = 2.0


@dataclass
class Path:
    poses: list[Pose] = field(default_factory=list)


Names = dict[str, Any]


def evaluate(source: str, env: Names | None = None, local: Names | None = None) -> Any:
    return compile_expression(source).evaluate({} if env is None else env, local)


def compile_error(source: Any) -> ExpressionError:
    with pytest.raises(ExpressionError) as info:
        compile_expression(source)
    return info.value


def evaluation_error(source: str, env: Names, local: Names | None = None) -> EvaluationError:
    expression = compile_expression(source)
    with pytest.raises(EvaluationError) as info:
        expression.evaluate(env, local)
    return info.value


# --- allowed constructs ---------------------------------------------------------

@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("42", 42),
        ("-7", -7),
        ("2.5", 2.5),
        ("1e3", 1000.0),
        ("'text'", "text"),
        ('"text"', "text"),
        ("True", True),
        ("False", False),
        ("None", None),
        ("[1, 'a', None]", [1, "a", None]),
        ("(1, 2)", (1, 2)),
        ("()", ()),
        ("{'a': 1, 'b': [2]}", {"a": 1, "b": [2]}),
        ("{1, 2}", {1, 2}),
    ],
)
def test_literals_evaluate_to_their_python_values(source: str, expected: Any) -> None:
    assert evaluate(source) == expected
    assert type(evaluate(source)) is type(expected)


@pytest.mark.parametrize(
    ("source", "expected"), [("true", True), ("false", False), ("null", None)]
)
def test_yaml_spellings_true_false_null_are_constants(source: str, expected: Any) -> None:
    expression = compile_expression(source)
    assert expression.evaluate({}) is expected
    assert expression.names == frozenset()
    assert expression.is_constant


def test_yaml_constants_win_over_blackboard_entries_of_the_same_name() -> None:
    assert evaluate("true", {"true": 0}) is True


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("a + b", 10), ("a - b", 4), ("a * b", 21), ("a / b", 7 / 3), ("a // b", 2),
        ("a % b", 1), ("a ** b", 343), ("-a", -7), ("+a", 7), ("-f", -0.5),
        ("a + f", 7.5), ("s + s", "abab"), ("s * 3", "ababab"), ("l + l", [1, 2, 1, 2]),
        ("l * 2", [1, 2, 1, 2]), ("2 ** -1", 0.5), ("-a // b", -3), ("-a % b", 2),
        ("2 ** 3 ** 2", 512), ("(a + b) * 2", 20),
    ],
)
def test_arithmetic_follows_python_semantics(source: str, expected: Any) -> None:
    env = {"a": 7, "b": 3, "f": 0.5, "s": "ab", "l": [1, 2]}
    assert evaluate(source, env) == expected


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("x == 1", True), ("x != 1", False), ("x < 2", True), ("x <= 1", True),
        ("x > 1", False), ("x >= 2", False), ("x in [1, 2]", True), ("x not in (1, 2)", False),
        ("n is None", True), ("n is not None", False), ("'b' in 'abc'", True),
        ("'k' in d", True), ("1 in d", False),
    ],
)
def test_each_comparison_operator_matches_python(source: str, expected: bool) -> None:
    assert evaluate(source, {"x": 1, "n": None, "d": {"k": 0}}) is expected


@pytest.mark.parametrize("x", [-1, 0, 1, 5, 10, 11, 2.5])
def test_chained_comparison_evaluates_like_python(x: float) -> None:
    assert evaluate("0 < x <= 10", {"x": x}) is (0 < x <= 10)
    assert evaluate("0 <= x < 10 != x", {"x": x}) is (0 <= x < 10 != x)


def test_chained_comparison_reads_each_operand_once() -> None:
    reads = []

    class Sensor:
        @property
        def value(self) -> int:
            reads.append(1)
            return 5

    assert evaluate("0 < sensor.value < 10", {"sensor": Sensor()}) is True
    assert len(reads) == 1


def test_chained_comparison_stops_at_the_first_false_link() -> None:
    # `missing` would raise if it were read.
    assert evaluate("1 > x < missing", {"x": 5}) is False


def test_not_and_or_have_python_value_semantics() -> None:
    env = {"zero": 0, "name": "bob", "empty": ""}
    assert evaluate("not zero", env) is True
    assert evaluate("not name", env) is False
    assert evaluate("empty or name", env) == "bob"
    assert evaluate("name and zero", env) == 0
    assert evaluate("zero or empty or name", env) == "bob"
    assert evaluate("name and empty and zero", env) == ""
    assert evaluate("name and 1 and 2", env) == 2


def test_and_or_short_circuit_so_later_operands_are_not_read() -> None:
    assert evaluate("false and missing") is False
    assert evaluate("true or missing") is True
    assert evaluate("x is not None and x.ready", {"x": None}) is False
    assert evaluate("false and missing or 'fallback'") == "fallback"


def test_conditional_expression_evaluates_only_the_chosen_branch() -> None:
    assert evaluate("'low' if battery < 0.2 else 'ok'", {"battery": 0.1}) == "low"
    assert evaluate("'low' if battery < 0.2 else 'ok'", {"battery": 0.9}) == "ok"
    assert evaluate("a if flag else missing", {"flag": True, "a": 1}) == 1


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("abs(-3)", 3), ("abs(x)", 2.5), ("min(3, 1, 2)", 1), ("max(l)", 9), ("min(l)", 1),
        ("max(x, 1)", 1), ("len(l)", 3), ("len(s)", 5), ("len(d)", 1), ("round(2.567)", 3),
        ("round(2.567, 2)", 2.57), ("round(1234, -2)", 1200), ("len([])", 0),
    ],
)
def test_allowed_functions_behave_like_the_builtins(source: str, expected: Any) -> None:
    env = {"x": -2.5, "l": [1, 9, 4], "s": "hello", "d": {"k": 1}}
    assert evaluate(source, env) == expected


def test_allowed_functions_are_exactly_the_documented_five() -> None:
    assert ALLOWED_FUNCTIONS == frozenset({"abs", "min", "max", "len", "round"})


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("l[0]", 10), ("l[-1]", 30), ("l[1:3]", [20, 30]), ("l[::2]", [10, 30]),
        ("l[:i]", [10]), ("l[i:]", [20, 30]), ("s[1:]", "bc"), ("d['k']", "v"),
        ("d[key]", "v"), ("t[(1, 2)]", "pair"), ("t[1, 2]", "pair"), ("grid[1][0]", 3),
    ],
)
def test_indexing_and_slicing_follow_python(source: str, expected: Any) -> None:
    env = {
        "l": [10, 20, 30], "s": "abc", "d": {"k": "v"}, "key": "k", "i": 1,
        "t": {(1, 2): "pair"}, "grid": [[1, 2], [3, 4]],
    }
    assert evaluate(source, env) == expected


def test_attribute_access_on_a_mapping_reads_its_keys() -> None:
    env = {"pose": {"x": 1.5, "position": {"z": 3}}, "d": {"keys": "a key, not the method"}}
    assert evaluate("pose.x", env) == 1.5
    assert evaluate("pose.position.z", env) == 3
    assert evaluate("d.keys", env) == "a key, not the method"


def test_attribute_access_works_on_any_mapping_type() -> None:
    assert evaluate("cfg.speed", {"cfg": MappingProxyType({"speed": 2})}) == 2


def test_attribute_access_on_an_object_reads_its_fields_like_a_ros_message() -> None:
    env = {"state": BatteryState(percentage=0.97), "path": Path([Pose(), Pose(x=4.0)])}
    assert evaluate("state.percentage > 0.95", env) is True
    assert evaluate("len(path.poses) > 0", env) is True
    assert evaluate("path.poses[-1].x", env) == 4.0
    assert evaluate("ns.a.b", {"ns": SimpleNamespace(a=SimpleNamespace(b=7))}) == 7


def test_local_names_take_precedence_over_the_blackboard() -> None:
    expression = compile_expression("msg.percentage > 0.95 and attempts < 3")
    env = {"msg": BatteryState(percentage=0.1), "attempts": 1}
    local = {"msg": BatteryState(percentage=0.99)}
    assert expression.evaluate(env) is False
    assert expression.evaluate(env, local) is True
    assert expression.evaluate({"attempts": 5}, local) is False


def test_local_names_alone_need_nothing_from_the_blackboard() -> None:
    assert evaluate("response.success", {}, {"response": SimpleNamespace(success=True)}) is True


def test_empty_local_means_blackboard_only() -> None:
    assert evaluate("x", {"x": 1}, {}) == 1


def test_evaluation_does_not_modify_env_or_local() -> None:
    env = {"a": 1}
    local = {"b": 2}
    assert evaluate("a + b", env, local) == 3
    assert env == {"a": 1}
    assert local == {"b": 2}


def test_names_are_the_free_top_level_names_read() -> None:
    source = "msg.percentage > 0.95 and attempts < len(path.poses) + max(a, 1)"
    expression = compile_expression(source)
    assert expression.names == frozenset({"msg", "attempts", "path", "a"})
    assert not expression.is_constant
    assert expression.source == source


def test_expressions_that_read_no_names_are_constant() -> None:
    expression = compile_expression("len('abc') + 2 ** 3 if true else null")
    assert expression.is_constant
    assert expression.names == frozenset()
    assert expression.evaluate({}) == 11


def test_a_bare_function_name_is_an_ordinary_blackboard_name() -> None:
    assert evaluate("len + 1", {"len": 4}) == 5
    assert compile_expression("len").names == frozenset({"len"})


def test_leading_and_trailing_whitespace_and_newlines_are_accepted() -> None:
    assert evaluate("  x + 1  ", {"x": 1}) == 2
    assert evaluate("(x +\n 1)\n", {"x": 1}) == 2
    assert evaluate("x  # comment", {"x": 1}) == 1


def test_constant_subexpressions_are_folded_at_compile_time() -> None:
    # The bound is hit while compiling, although `x` is only known at run time.
    assert "bits" in compile_error("x + 9 ** 9 ** 9").message
    expression = compile_expression("x * (2 ** 10 + len('abc'))")
    assert expression.evaluate({"x": 2}) == 2054


def test_folded_constant_containers_are_fresh_for_each_evaluation() -> None:
    expression = compile_expression("[[1, 2], {'a': [3]}]")
    first = expression.evaluate({})
    first[0].append(99)
    first[1]["a"].append(99)
    assert expression.evaluate({}) == [[1, 2], {"a": [3]}]
    shared = compile_expression("x or [1]")
    shared.evaluate({"x": 0}).append(2)
    assert shared.evaluate({"x": 0}) == [1]


def test_failing_constant_subexpressions_fail_when_evaluated_not_when_compiled() -> None:
    expression = compile_expression("1 / 0 if flag else 1")
    assert expression.evaluate({"flag": False}) == 1
    with pytest.raises(EvaluationError, match="ZeroDivisionError"):
        expression.evaluate({"flag": True})


def test_bounded_operations_below_their_limits_are_allowed() -> None:
    assert evaluate("2 ** 2048").bit_length() == 2049
    assert len(evaluate("'a' * 10000")) == 10000
    assert len(evaluate("[0] * n", {"n": 10000})) == 10000
    assert evaluate("(-1) ** 100001") == -1
    assert evaluate("2.0 ** 0.5") == math.sqrt(2)
    assert len(evaluate("[[0] * 100] * 100")) == 100


# --- refused at compile time ----------------------------------------------------

@pytest.mark.parametrize(
    ("source", "problem"),
    [
        ("__import__('os')", "'__import__'"),
        ("().__class__", "'__class__'"),
        ("x.__class__", "'__class__'"),
        ("x.__class__.__mro__", "'__class__'"),
        ("_a & _b", "'_a'"),
        ("_secret", "'_secret'"),
        ("a._b", "'_b'"),
        ("9**9**9", "4096 bits"),
        ("10**10**5", "4096 bits"),
        ("2 ** 5000", "4096 bits"),
        ("(2 ** 2048) * (2 ** 2048)", "integer product"),
        ("'a'*10**9", "repetition would create 1000000000 items"),
        ("10**9 * 'a'", "repetition"),
        ("[0] * 10001", "repetition"),
        ("[[0] * 10000] * 10000", "repetition"),
        ("['abc'] * 5000", "repetition"),
        ("round(1, 10 ** 6)", "round()"),
        ("'%s' % x", "string formatting"),
        ("'%*d' % (10 ** 9, 1)", "string formatting"),
        ("x" * 3000, "too long"),
        ("-" * 5000 + "1", "too long"),
        ("(" * 200 + "1" + ")" * 200, "nested too deeply"),
        ("[" * 60 + "]" * 60, "nested too deeply"),
        ("-" * 60 + "1", "nested too deeply"),
        ("not " * 60 + "x", "nested too deeply"),
        ("[" + ", ".join(["1"] * 600) + "]", "too large"),
        ("lambda: 1", "lambda"),
        ("(lambda: 1)()", "lambda"),
        ("[x for x in y]", "list comprehension"),
        ("{x for x in y}", "set comprehension"),
        ("{x: 1 for x in y}", "dict comprehension"),
        ("(x for x in y)", "generator expression"),
        ("max(x for x in y)", "generator expression"),
        ("eval('1')", "unknown function 'eval'"),
        ("exec('x')", "unknown function 'exec'"),
        ("getattr(a, 'b')", "unknown function 'getattr'"),
        ("open('/etc/passwd')", "unknown function 'open'"),
        ("x.get('a')", "method 'get'"),
        ("'a'.upper()", "method 'upper'"),
        ("l[0]()", "calling"),
        ("(y := 1)", "assignment expression (:=)"),
        ("f'{x}'", "f-string"),
        ("f'plain'", "f-string"),
        ("a & b", "operator '&'"),
        ("a | b", "operator '|'"),
        ("a ^ b", "operator '^'"),
        ("~a", "operator '~'"),
        ("a << 1", "operator '<<'"),
        ("a >> 1", "operator '>>'"),
        ("a @ b", "operator '@'"),
        ("max(a, key=len)", "keyword argument 'key'"),
        ("max(a, default=0)", "keyword argument 'default'"),
        ("max(*a)", "'*' argument"),
        ("max(**a)", "'**' argument"),
        ("[*a]", "starred expression"),
        ("{**a}", "dict unpacking"),
        ("b'bytes'", "bytes literal"),
        ("1j", "complex number"),
        ("...", "Ellipsis"),
        ("await x", "await"),
        ("(yield)", "yield"),
        ("x[1:2, 3]", "slice"),
        ("len(a, b)", "len() takes 1 argument"),
        ("round()", "round() takes 1 or 2 arguments"),
        ("min()", "min() takes at least 1 argument"),
        ("x = 1", "syntax error"),
        ("x +", "syntax error"),
        ("import os", "syntax error"),
        ("x; y", "syntax error"),
        ("'unterminated", "syntax error"),
        ("a\x00b", "null bytes"),
        ("", "empty"),
        ("   \n ", "empty"),
    ],
)
def test_refused_input_raises_expression_error_naming_the_problem(
    source: str, problem: str
) -> None:
    error = compile_error(source)
    assert problem in error.message
    assert error.source == source
    assert problem in str(error)


@pytest.mark.parametrize("value", [5, None, b"x > 1", ["x"], True])
def test_non_string_input_raises_expression_error(value: Any) -> None:
    assert "must be a string" in compile_error(value).message


def test_unknown_function_suggests_a_close_allowed_name() -> None:
    error = compile_error("lenn(path)")
    assert "did you mean 'len'?" in error.message
    assert "allowed: abs, len, max, min, round" in error.message
    assert "did you mean" not in compile_error("foo(1)").message
    assert compile_error("foo(1)").message == (
        "unknown function 'foo' (allowed: abs, len, max, min, round)"
    )


@pytest.mark.parametrize(
    ("source", "column"),
    [
        ("x + _y", 4),
        ("a._b", 2),
        ("a.b._c", 4),
        ("1 + foo(2)", 4),
        ("a & b", 2),
        ("(a) | (b)", 4),
        ("9**9**9", 1),
        ("x + 'a' * 10 ** 9", 8),
        ("max(1, key=2)", 7),
        ("max(1, *a)", 7),
        ("  _x", 2),
        ("é + _x", 4),
        ("'日本' + _x", 7),
        ("(1 +\n _x)", 6),
        ("(1 +\r\n _x)", 7),
        ("[x for x in y]", 0),
        ("x if (y := 1) else z", 6),
        ("x + )", 4),
    ],
)
def test_error_column_points_at_the_offending_part(source: str, column: int) -> None:
    error = compile_error(source)
    assert error.column == column
    assert str(error).endswith(f" at column {column + 1}")


def test_expression_error_text_quotes_the_source_and_1_based_column() -> None:
    error = compile_error("x + _y")
    assert str(error) == (
        "name '_y' is not allowed (names starting with '_' are private) "
        "in expression 'x + _y' at column 5"
    )
    assert isinstance(error, ValueError)


def test_expression_error_text_shortens_very_long_sources() -> None:
    error = compile_error("x" * 100_000)
    assert error.source == "x" * 100_000
    assert len(str(error)) < 400


def test_errors_survive_pickling_for_multiprocess_tools() -> None:
    error = pickle.loads(pickle.dumps(compile_error("a._b")))
    assert (error.source, error.column) == ("a._b", 2)
    assert error.message == "attribute '_b' is not allowed (names starting with '_' are private)"
    runtime = pickle.loads(pickle.dumps(evaluation_error("y", {})))
    assert str(runtime) == "name 'y' is not defined (expression 'y')"


# --- run-time errors ------------------------------------------------------------

def test_unknown_name_raises_evaluation_error_naming_it() -> None:
    error = evaluation_error("x > 1", {})
    assert error.message == "name 'x' is not defined"
    assert error.source == "x > 1"
    assert str(error) == "name 'x' is not defined (expression 'x > 1')"


def test_name_missing_from_both_local_and_env_is_reported() -> None:
    error = evaluation_error("msg.data + offset", {}, {"msg": SimpleNamespace(data=1)})
    assert error.message == "name 'offset' is not defined"


def test_missing_mapping_key_raises_evaluation_error_listing_keys() -> None:
    error = evaluation_error("pose.z", {"pose": {"x": 1, "y": 2}})
    assert error.message == "no key 'z' in pose (keys: 'x', 'y')"
    assert "no key 'q' in d" in evaluation_error("d['q']", {"d": {}}).message


def test_missing_object_attribute_raises_evaluation_error() -> None:
    error = evaluation_error("msg.percentag", {"msg": BatteryState()})
    assert error.message == "msg (BatteryState) has no attribute 'percentag'"


def test_index_out_of_range_raises_evaluation_error() -> None:
    error = evaluation_error("path.poses[3]", {"path": Path([Pose()])})
    assert error.message == "index 3 out of range for path.poses (length 1)"


@pytest.mark.parametrize(
    ("source", "env", "problem"),
    [
        ("1 / 0", {}, "ZeroDivisionError: division by zero"),
        ("x / 0", {"x": 1}, "ZeroDivisionError"),
        ("x % 0", {"x": 1}, "ZeroDivisionError"),
        ("'a' < 1", {}, "TypeError: '<' not supported between instances of 'str' and 'int'"),
        ("x < y", {"x": "a", "y": 1}, "not supported"),
        ("len(x)", {"x": 3}, "TypeError"),
        ("max(l)", {"l": []}, "ValueError"),
        ("x ** y", {"x": 10, "y": 100_000}, "power would exceed 4096 bits"),
        ("x * y", {"x": 2 ** 3000, "y": 2 ** 3000}, "integer product"),
        ("s * n", {"s": "a", "n": 10 ** 9}, "repetition would create"),
        ("l * n", {"l": [[0] * 100], "n": 1000}, "repetition would create"),
        ("round(x, n)", {"x": 5, "n": -(10 ** 9)}, "round()"),
        ("fmt % x", {"fmt": "%s", "x": 1}, "string formatting"),
        ("x.y", {"x": None}, "has no attribute 'y'"),
        ("x[0]", {"x": None}, "TypeError"),
        ("2.0 ** x", {"x": 10 ** 5}, "OverflowError"),
        ("{l: 1}", {"l": []}, "unhashable"),
    ],
)
def test_run_time_problems_raise_evaluation_error_with_a_useful_message(
    source: str, env: dict[str, Any], problem: str
) -> None:
    error = evaluation_error(source, env)
    assert problem in error.message
    assert error.source == source


def test_exceptions_from_blackboard_values_become_evaluation_errors() -> None:
    class Broken:
        def __lt__(self, other: object) -> bool:
            raise RuntimeError("sensor offline")

        @property
        def reading(self) -> float:
            raise KeyError("not a name")

    assert "RuntimeError: sensor offline" in evaluation_error("b < 1", {"b": Broken()}).message
    error = evaluation_error("b.reading", {"b": Broken()})
    assert "KeyError" in error.message
    assert isinstance(error.__cause__, KeyError)


def test_a_non_mapping_env_is_an_evaluation_error() -> None:
    expression = compile_expression("x")
    with pytest.raises(EvaluationError):
        expression.evaluate(None)  # type: ignore[arg-type]
    with pytest.raises(EvaluationError):
        expression.evaluate(None, {"y": 1})  # type: ignore[arg-type]


def test_expression_repr_shows_the_source() -> None:
    assert repr(compile_expression("x > 1")) == "Expression('x > 1')"
    assert isinstance(compile_expression("x"), Expression)


# --- properties -----------------------------------------------------------------

TOKENS = [
    "x", "y", "s", "l", "d", "msg", "msg.percentage", ".", "percentage", "_x", "__class__",
    "(", ")", "[", "]", "{", "}", ",", ":", "+", "-", "*", "/", "//", "%", "**", "<", "<=",
    "==", "!=", ">", "in", "not", "and", "or", "is", "if", "else", "lambda", "for", "0", "1",
    "2", "9", "10", "0.5", "1e308", "-1", "'a'", '"b"', "'%s'", "true", "false", "null",
    "None", "len", "max", "min", "abs", "round", "eval", "=", ":=", "&", "~", "@", "yield",
    "await", "j", "\n", "#", "\\", "'", "${", "f'", "b'",
]

ENV: dict[str, Any] = {
    "x": 3, "y": 0.5, "s": "ab", "l": [1, 2, 3], "d": {"k": 1},
    "msg": BatteryState(percentage=0.9),
}


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=120))
def test_compiling_arbitrary_text_raises_only_expression_error(text: str) -> None:
    try:
        compile_expression(text)
    except ExpressionError:
        pass


@settings(max_examples=400)
@given(st.lists(st.sampled_from(TOKENS), max_size=14), st.sampled_from([" ", ""]))
def test_random_token_soup_raises_only_expression_error_or_evaluation_error(
    tokens: list[str], separator: str
) -> None:
    try:
        expression = compile_expression(separator.join(tokens))
    except ExpressionError:
        return
    try:
        expression.evaluate(ENV)
    except EvaluationError:
        pass


_LEAF_VALUES = st.one_of(
    st.integers(min_value=-(2 ** 70), max_value=2 ** 70),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.text(alphabet="ab%{}'\"", max_size=4),
    st.sampled_from([True, False, None]),
)


_OPERATORS = ["+", "-", "*", "/", "//", "%", "**", "<", "<=", "==", "!=", ">", ">=",
              "in", "not in", "and", "or"]


def _compound(children: st.SearchStrategy[str], operators: list[str]) -> st.SearchStrategy[str]:
    binary = st.sampled_from(operators)
    return st.one_of(
        st.tuples(children, binary, children).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(["-", "+", "not "]), children).map(lambda t: f"({t[0]}{t[1]})"),
        st.tuples(children, children, children).map(lambda t: f"({t[0]} if {t[1]} else {t[2]})"),
        st.tuples(
            st.sampled_from(sorted(ALLOWED_FUNCTIONS)), st.lists(children, min_size=1, max_size=2)
        ).map(lambda t: f"{t[0]}({', '.join(t[1])})"),
        st.lists(children, max_size=3).map(lambda items: f"[{', '.join(items)}]"),
        st.tuples(children, children).map(lambda t: f"{t[0]}[{t[1]}]"),
        st.tuples(children, children, children).map(lambda t: f"{t[0]}[{t[1]}:{t[2]}]"),
        st.tuples(children, st.sampled_from(["percentage", "k", "real"]))
        .map(lambda t: f"{t[0]}.{t[1]}"),
    )


def _sources(leaves: list[str], operators: list[str]) -> st.SearchStrategy[str]:
    """Valid expression sources built from the given leaves."""
    return st.recursive(
        st.sampled_from(leaves), lambda children: _compound(children, operators), max_leaves=8
    )


@settings(max_examples=300)
@given(_sources(["x", "y", "s", "l", "d", "msg", "true", "null", "2", "0", "'ab'", "10 ** 3"],
                _OPERATORS + ["is", "is not"]))
def test_evaluating_random_valid_expressions_raises_only_evaluation_error(source: str) -> None:
    try:
        expression = compile_expression(source)
    except ExpressionError:
        return  # a bound hit while folding constants
    try:
        expression.evaluate(ENV)
    except EvaluationError:
        pass


@settings(max_examples=200)
# Identity (`is`) is left out: it depends on object identity, which folding may change.
@given(
    _sources([f"v{i}" for i in range(4)], _OPERATORS),
    st.lists(_LEAF_VALUES, min_size=4, max_size=4),
)
def test_constant_folding_agrees_with_run_time_evaluation(shape: str, values: list[Any]) -> None:
    env = {f"v{i}": value for i, value in enumerate(values)}
    literal = shape
    for name, value in env.items():
        literal = literal.replace(name, f"({value!r})")
    try:
        folded = compile_expression(literal)
    except ExpressionError:
        return  # too large once literals are spelled out, or a bound hit while folding
    assert folded.is_constant
    run_time = compile_expression(shape)
    try:
        expected = repr(run_time.evaluate(env))
    except EvaluationError:
        with pytest.raises(EvaluationError):
            folded.evaluate({})
        return
    assert repr(folded.evaluate({})) == expected
