"""BehaviorTree.CPP scripts translated to bt_ros expressions (bt_ros.btcpp.script).

The translations are pinned as text; their meaning is checked against BT.CPP 4.8
itself (behaviortreepy): the same condition evaluated by a ``ScriptCondition`` and by
the translated bt_ros expression must give the same SUCCESS, FAILURE or error, on
fixed cases (precedence, 4.8's right-to-left arithmetic chains, strings) and on random
small expressions (hypothesis) drawn from the part of the language where the two
agree by design (README lists where they do not).
"""
from __future__ import annotations

import importlib.util
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bt_ros.btcpp.script import MAX_NESTING, MAX_SCRIPT_LENGTH, MAX_STATEMENTS, ScriptError, translate_condition, translate_script
from bt_ros.expressions import EvaluationError, compile_expression

needs_btcpp = pytest.mark.skipif(
    importlib.util.find_spec("behaviortreepy") is None, reason="behaviortreepy (BehaviorTree.CPP 4.8) not installed"
)
BLACKBOARD: dict[str, Any] = {"x": 3, "y": 2.5, "s": "ab", "z": 0}


# -- the translation, operator by operator ---------------------------------------------

@pytest.mark.parametrize("script, expected", [
    ("x == 3", "x == 3"),
    ("x != 3", "x != 3"),
    ("x < 3", "x < 3"),
    ("x <= 3", "x <= 3"),
    ("x > 3", "x > 3"),
    ("x >= 3", "x >= 3"),
    ("x < y <= 4", "x < y <= 4"),
    ("x == 1 && y == 2", "(x == 1) and (y == 2)"),
    ("x == 1 || y == 2", "(x == 1) or (y == 2)"),
    ("!z", "not z"),
    ("!!z", "not (not z)"),
    ("-x == -3", "(-x) == (-3)"),
    ("x + 1 == 4", "(x + 1) == 4"),
    ("x * 2 - 1", "(x * 2) - 1"),
    ("x / 2", "x / 2"),
    ("s .. 'c'", "s + 'c'"),
    ("s .. 1 .. 2.5 .. true", "((s + '1') + '2.500000') + '1'"),  # literals as BT.CPP prints them
    ("x > 2 ? y : 0", "y if (x > 2) else 0"),
    ("'single' == \"double\"", "'single' == 'double'"),
    ("0x1F == 31", "31 == 31"),
    ("1e2 + 1.5", "100.0 + 1.5"),
    ("+5", "5"),
    ("true && !false", "true and (not false)"),
    ("@x == 3", "x == 3"),  # one blackboard per bt_ros tree
    ("(x == 3)", "x == 3"),
    ("x\n  == 3", "x == 3"),
])
def test_each_operator_translates_to_its_bt_ros_form(script, expected):
    assert translate_condition(script) == expected
    compile_expression(expected)  # and loads


@pytest.mark.parametrize("script, expected", [
    # BT.CPP 4.8 folds + - * / chains from the right (fixed in 4.9, issue #1029)
    ("5 - 3 - 1", "5 - (3 - 1)"),
    ("20 / 2 / 5", "20 / (2 / 5)"),
    ("2 - 1 + 1", "2 - (1 + 1)"),
    ("8 - 2 * 3 - 1", "8 - ((2 * 3) - 1)"),
    ("12 / 2 * 3", "12 / (2 * 3)"),
    ("2 + 3 * 4", "2 + (3 * 4)"),
    # && and || bind equally and fold from the left
    ("x || y && z", "(x or y) and z"),
    ("x && y || z", "(x and y) or z"),
    ("x == 1 || x == 2 && y", "((x == 1) or (x == 2)) and y"),
])
def test_precedence_and_associativity_follow_btcpp_4_8(script, expected):
    assert translate_condition(script) == expected


def test_enums_become_their_integers_and_keys_can_be_renamed():
    assert translate_condition("color != BLUE", enums={"BLUE": 2}) == "color != 2"
    with pytest.raises(ValueError, match="enum 'RED' must be a 64-bit integer"):
        translate_condition("x", enums={"RED": "0"})
    assert translate_condition("@x == y", key=lambda name: "root_" + name.lstrip("@")) == "root_x == root_y"


@pytest.mark.parametrize("script, expected", [
    ("a := 1", [("a", "1")]),
    ("a := 1; b := a + 1", [("a", "1"), ("b", "a + 1")]),
    ("a = x", [("a", "(a, x)[1]")]),  # reads a first: a missing key fails, as in BT.CPP
    ("a += 2", [("a", "a + 2")]),
    ("a -= x * 2", [("a", "a - (x * 2)")]),
    ("a *= 2", [("a", "a * 2")]),
    ("a /= 2", [("a", "a / 2")]),
    ("msg := 'n=' .. 'x'", [("msg", "'n=' + 'x'")]),
    ("a := x > 1 ? 'big' : 'small'", [("a", "'big' if (x > 1) else 'small'")]),
    ("  a := 1  ;  b := 2  ", [("a", "1"), ("b", "2")]),
])
def test_scripts_become_ordered_assignments(script, expected):
    assert translate_script(script) == expected


def test_assign_existing_fails_on_a_missing_key_and_works_on_a_present_one():
    (key, source), = translate_script("a = 5")
    expression = compile_expression(source)
    with pytest.raises(EvaluationError, match="'a' is not defined"):
        expression.evaluate({})
    assert expression.evaluate({"a": 1}) == 5


# -- errors, with the offset into the script -------------------------------------------

@pytest.mark.parametrize("script, offset, message", [
    ("", 0, "empty script"),
    ("   ", 3, "empty script"),
    ("x == 3;", 6, "trailing ';'"),
    ("x == 3 ;; y", 8, "expected operand"),
    ("x +", 3, "expected operand at the end"),
    ("(x == 3", 7, "expected ')'"),
    ("x == 3 y", 7, "expected ';'"),
    ("x + 1 & 1", 6, "bitwise operator '&' cannot be mixed with arithmetic"),
    ("!x + 1", 3, "arithmetic operator '+' cannot be mixed with bitwise"),
    ("-x .. 'a'", 3, "string concatenation operator '..' cannot be mixed"),
    ("~x == -4", 6, "cannot be mixed"),
    ("!z && y - 1 == 1", 8, "cannot be mixed"),  # one group per level, across && and ||
    ("x + 1 == 4 ? 1 : s .. 'c'", 19, "cannot be mixed"),
    ("(x + 1) & 1", 8, "bitwise operator '&' has no bt_ros expression form"),
    ("~x", 0, "bitwise operator '~' has no bt_ros"),
    ("x ? 1 : 0 ? 1 : 0", 10, "'?' cannot be chained"),
    ("x ? 1 0", 6, "expected ':'"),
    ("1.", 1, "invalid suffix on integer literal"),
    ("12abc", 2, "invalid suffix on integer literal"),
    ("1.5x", 3, "invalid suffix on double literal"),
    ("0xG", 2, "hexadecimal digit"),
    ("9223372036854775808", 0, "integer overflow"),
    ("1e999", 0, "out of range"),
    ("'abc", 0, "unterminated string"),
    ("'caf\u00e9'", 4, "ASCII only"),
    ("x # 1", 2, "unexpected character '#'"),
    ("x . y", 2, "unexpected character '.'"),
    ("in == 1", 0, "blackboard key 'in' has no bt_ros form"),
    ("_private == 1", 0, "blackboard key '_private'"),
    ("null == 1", 0, "blackboard key 'null'"),
    ("(a := 1) == 1", 3, "assignment (:=) inside an expression"),  # BT.CPP allows it
    ("a := 1", 2, "a condition cannot assign"),
    ("x == 1; y == 2", 8, "single expression"),
    ("(" * (MAX_NESTING + 1) + "1" + ")" * (MAX_NESTING + 1), MAX_NESTING, "nested too deeply"),
    ("-" * (MAX_NESTING + 2) + "1", MAX_NESTING, "nested too deeply"),
    ("x" * (MAX_SCRIPT_LENGTH + 1), 0, "too long"),
])
def test_bad_conditions_raise_script_error_at_the_offending_character(script, offset, message):
    with pytest.raises(ScriptError) as caught:
        translate_condition(script)
    assert message in caught.value.message
    assert caught.value.offset == offset, caught.value


@pytest.mark.parametrize("script, offset, message", [
    ("x == 1", 0, "assigns nothing"),
    ("a := 1; x + 1", 8, "assigns nothing"),
    ("1 := 2", 0, "left side of ':=' must be a blackboard key"),
    ("BLUE := 2", 0, "left side"),
    ("a := b := 1", 7, "':=' cannot be chained"),
    ("a := 1;", 6, "trailing ';'"),
    (";".join(["a := 1"] * (MAX_STATEMENTS + 1)), 7 * MAX_STATEMENTS, "more than"),
])
def test_bad_scripts_raise_script_error_at_the_offending_character(script, offset, message):
    with pytest.raises(ScriptError) as caught:
        translate_script(script, enums={"BLUE": 2})
    assert message in caught.value.message
    assert caught.value.offset == offset, caught.value


def test_a_translation_over_the_expression_bounds_is_a_script_error():
    long_chain = "<".join(["x"] * 600)  # one comparison of 600 operands: over 500 expression nodes
    with pytest.raises(ScriptError, match="translated expression is refused") as caught:
        translate_condition(long_chain)
    assert caught.value.offset == 0


def test_script_error_is_a_value_error_with_a_readable_text():
    error = ScriptError("expected operand", 4)
    assert isinstance(error, ValueError)
    assert str(error) == "expected operand (at character 5 of the script)"


# -- the same condition in both engines ------------------------------------------------

def bt_ros_outcome(script: str) -> str:
    try:
        expression = compile_expression(translate_condition(script))
    except ScriptError:
        return "error"
    try:
        return "SUCCESS" if expression.holds(BLACKBOARD) else "FAILURE"
    except EvaluationError:
        return "error"


class _BTCPP:
    """One behaviortreepy factory for many ScriptCondition trees."""

    def __init__(self) -> None:
        import behaviortreepy

        self.factory = behaviortreepy.BehaviorTreeFactory()

    def outcome(self, script: str) -> str:
        code = script.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
        try:
            tree = self.factory.create_tree_from_text(
                '<root BTCPP_format="4"><BehaviorTree ID="M">'
                f'<ScriptCondition code="{code}"/></BehaviorTree></root>')
            board = tree.root_blackboard()
            board.set_int("x", BLACKBOARD["x"])
            board.set_double("y", BLACKBOARD["y"])
            board.set_string("s", BLACKBOARD["s"])
            board.set_int("z", BLACKBOARD["z"])
            return tree.tick_exactly_once().name
        except RuntimeError:
            return "error"


@pytest.fixture(scope="module")
def btcpp() -> _BTCPP:
    pytest.importorskip("behaviortreepy")
    return _BTCPP()


@needs_btcpp
@pytest.mark.parametrize("script", [
    "5 - 3 - 1 == 3", "5 - 3 - 1 == 1", "20 / 2 / 5 == 50", "2 - 1 + 1 == 0", "8 - 2 * 3 - 1 == 3",
    "12 / 2 * 3 == 2", "2 * 3 + 1 == 7", "x - 1 - 1 == 3", "-x == -3", "- x < 0", "--x == 3",
    "x == 3 || s == 'zz' && false", "1 || 1 && 0", "0 && 0 || 1", "!z", "!(x == 3)",
    "x < 4 < 2", "x < 4 > 0", "x == 3 && y == 2.5", "y * 2 == 5", "x / 2 == 1.5",
    "s == 'ab' && s != 'x'", "s < 'b'", "s .. 'c' == 'abc'", "s .. 1 == 'ab1'", "'ab' .. 'c' == s .. 'c'",
    "(x > 2 ? 2 : 0) == 2", "(z ? 1 : 5) == 5", "0x10 == 16", "1e2 == 100", "+5 == 5", "@x == 3",
    "x == 3;", "x + 1 & 1", "!x + 1", "x ? 1 : 0 ? 1 : 0", "1.", "12abc", "0xG", "nope == 1",
    "s + 1 == 1", "x + 1 == 4 && s .. 'c' == 'abc'", "x + 1 == 4 && (s .. 'c' == 'abc')",
    "x == 3 ? s .. 'c' == 'abc' : x + 1 == 4", "x + 1 == 4 ? 1 : s .. 'c' == 'abc'", "!z && y - 1 == 1.5",
    "!(z) || (y - 1 == 1.5)",
])
def test_fixed_conditions_agree_with_btcpp(btcpp, script):
    assert bt_ros_outcome(script) == btcpp.outcome(script), translate_or_error(script)


def translate_or_error(script: str) -> str:
    try:
        return translate_condition(script)
    except ScriptError as exc:
        return str(exc)


# Random small conditions from the agreeing part of the language: numbers that are
# exact in binary (so BT.CPP's epsilon equality is plain equality), divisions by 2
# only, && / || / ! over comparisons and booleans (BT.CPP refuses other operands).
_NUMBER_ATOMS = st.sampled_from(["x", "y", "z", "0", "1", "2", "7", "0.5", "1.5", "(x)"])


def _numbers() -> st.SearchStrategy[str]:
    return st.recursive(
        _NUMBER_ATOMS,
        lambda inner: st.one_of(
            st.tuples(inner, st.sampled_from(["+", "-", "*"]), inner).map(" ".join),
            inner.map(lambda a: f"({a})"),
            inner.map(lambda a: f"-({a})"),
            inner.map(lambda a: f"({a} / 2)"),
            st.tuples(_comparisons(_NUMBER_ATOMS), inner, inner).map(lambda t: f"({t[0]} ? {t[1]} : {t[2]})"),
        ),
        max_leaves=5,
    )


def _comparisons(numbers: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    return st.tuples(numbers, st.sampled_from(["==", "!=", "<", "<=", ">", ">="]), numbers).map(" ".join)


def _conditions() -> st.SearchStrategy[str]:
    atoms = st.one_of(_comparisons(_numbers()), st.sampled_from(["true", "false", "s == 'ab'", "s .. 'c' != 'x'"]))
    return st.recursive(
        atoms,
        lambda inner: st.one_of(
            st.tuples(inner, st.sampled_from(["&&", "||"]), inner).map(" ".join),
            inner.map(lambda a: f"!({a})"),
            inner.map(lambda a: f"({a})"),
        ),
        max_leaves=4,
    )


@needs_btcpp
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(_conditions())
def test_random_conditions_evaluate_like_btcpp_script_condition(btcpp, script):
    assert bt_ros_outcome(script) == btcpp.outcome(script), (script, translate_or_error(script))


# -- scripts: the same assignments in both engines ---------------------------------------

def bt_ros_script(code: str, keys: list[str]) -> dict[str, Any] | str:
    data: dict[str, Any] = {"x": 3}
    try:
        for key, source in translate_script(code):
            data[key] = compile_expression(source).evaluate(data)
    except (ScriptError, EvaluationError):
        return "error"
    return {key: data.get(key) for key in keys}


def btcpp_script(code: str, keys: list[str]) -> dict[str, Any] | str:
    import behaviortreepy

    text = code.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    try:
        tree = behaviortreepy.BehaviorTreeFactory().create_tree_from_text(
            f'<root BTCPP_format="4"><BehaviorTree ID="M"><Script code="{text}"/></BehaviorTree></root>')
        board = tree.root_blackboard()
        board.set_int("x", 3)
        tree.tick_exactly_once()
    except RuntimeError:
        return "error"
    out: dict[str, Any] = {}
    for key in keys:
        try:
            out[key] = board.get_double(key)
        except Exception:  # noqa: BLE001 - a text value
            out[key] = board.get_string(key)
    return out


@needs_btcpp
@pytest.mark.parametrize("code, keys", [
    ("a := 7.0; a /= 2", ["a"]),
    ("x += 1; x *= 3", ["x"]),
    ("a := 'p'; a += 'q'", ["a"]),
    ("a := 'p'; a += 1", ["a"]),
    ("a := x; a = a + 1", ["a"]),
    ("a := true; a += 1", ["a"]),
    ("b = 1", ["b"]),
    ("a := 2; b := a * 2; c := b - a - 1", ["a", "b", "c"]),
    ("m := x > 2 ? 'big' : 'small'; n := m .. '!'", ["m", "n"]),
])
def test_scripts_assign_like_btcpp(code, keys):
    assert bt_ros_script(code, keys) == btcpp_script(code, keys)


@needs_btcpp
@pytest.mark.parametrize("code, theirs, ours", [
    # BT.CPP keeps a key's type; bt_ros lets the new value replace the old (README table)
    ("x /= 2", "error", {"x": 1.5}),
    ("x := 2.5", "error", {"x": 2.5}),
    ("a := 1; a = 'txt'", "error", {"a": "txt"}),
])
def test_documented_difference_keys_keep_no_type(code, theirs, ours):
    keys = list(ours)
    assert btcpp_script(code, keys) == theirs
    assert bt_ros_script(code, keys) == ours


@needs_btcpp
@pytest.mark.parametrize("script, theirs, ours", [
    ("'3' == x", "SUCCESS", "FAILURE"),            # BT.CPP converts the string to a number
    ("0.1 + 0.2 == 0.3", "SUCCESS", "FAILURE"),    # BT.CPP: equal within float epsilon
    ("1 / 0 > 1", "SUCCESS", "error"),             # BT.CPP: inf; bt_ros: division by zero
    ("x .. 'a' == '3a'", "SUCCESS", "error"),      # no number-to-text conversion for keys
    ("2 && 1", "error", "SUCCESS"),                # BT.CPP: only 0/1 are booleans
    ("0 && nope", "error", "FAILURE"),             # bt_ros stops at the left side
    ("x", "error", "SUCCESS"),                     # a condition's value: truthiness in bt_ros
])
def test_documented_differences_in_conditions(btcpp, script, theirs, ours):
    assert btcpp.outcome(script) == theirs
    assert bt_ros_outcome(script) == ours


# -- untrusted input: any text gives a translation or a ScriptError ------------------------

@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="xy@_ 1.5e0xF'\"+-*/=:!<>&|^~?();.\n\\é#\u0663", max_size=40))
def test_any_text_translates_or_raises_script_error_with_an_offset_inside_it(text):
    for translate in (translate_condition, translate_script):
        try:
            translated = translate(text)
        except ScriptError as exc:
            assert 0 <= exc.offset <= len(text)
        else:
            sources = [translated] if isinstance(translated, str) else [source for _, source in translated]
            for source in sources:
                compile_expression(source)  # what is returned always loads


@pytest.mark.parametrize("script", [
    "-".join(["x"] * 999),                  # right-to-left: nests at every operator
    " && ".join(["x"] * 400),               # left to right: nests too
    "a := " + "*".join(["2"] * 997),
    "x == (" + "-".join(["1"] * 60) + ")",
])
def test_long_operator_chains_are_refused_not_a_recursion_error(script):
    with pytest.raises(ScriptError, match="nested too deeply") as caught:
        (translate_script if script.startswith("a :=") else translate_condition)(script)
    assert 0 <= caught.value.offset < len(script)


@pytest.mark.parametrize("code, message, at", [
    ("x:='3'*2", "'*' needs numbers, not text", 7),
    ("x:=2*'3'", "'*' needs numbers, not text", 5),
    ("x:=y*'ab'", "'*' needs numbers, not text", 5),
    ("x:='a'-'b'", "'-' needs numbers, not text", 7),
    ("x:='a'/2", "'/' needs numbers, not text", 7),
    ("x:='3'+2", "'+' adds text only to text", 7),
    ("x:=2 + '3'", "'+' adds text only to text", 6),
])
@needs_btcpp
def test_arithmetic_on_text_is_refused_as_btcpp_refuses_it(code, message, at):
    # BT.CPP: "Operation not permitted". Translated as written, Python made '3' * 2 into '33'.
    import behaviortreepy as btcpp

    with pytest.raises(ScriptError) as info:
        translate_script(code)
    assert info.value.message.startswith(message) and info.value.offset + 1 == at
    xml = f'<root BTCPP_format="4"><BehaviorTree ID="M"><Script code="y:=2; {code}"/></BehaviorTree></root>'
    with pytest.raises(RuntimeError, match="Operation not permitted"):
        btcpp.BehaviorTreeFactory().create_tree_from_text(xml).tick_once()


@pytest.mark.parametrize("code, expected", [
    ("x:='a'+'b'", "'a' + 'b'"), ("x:=y+'b'", "y + 'b'"), ("x:=y*2", "y * 2"), ("x:='a'..2", "'a' + '2'"),
])
def test_text_joined_with_plus_or_dots_still_translates(code, expected):
    assert translate_script(code) == [("x", expected)]
