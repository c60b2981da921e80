"""Tests for bt_ros.templates: ``${expr}`` substitution in fields and log text."""
from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_ros.expressions import EvaluationError, ExpressionError
from bt_ros.templates import CompiledValue, Template, compile_template, compile_value

ENV: dict[str, Any] = {
    "battery": 0.5, "count": 3, "flag": True, "name": "bob", "path": [1, 2],
    "pose": {"x": 1.0, "y": 2.0}, "nothing": None,
}


Names = dict[str, Any]


def render(text: str, env: Names | None = None, local: Names | None = None) -> Any:
    return compile_template(text).render(ENV if env is None else env, local)


def template_error(text: Any) -> ExpressionError:
    with pytest.raises(ExpressionError) as info:
        compile_template(text)
    return info.value


# --- Template -------------------------------------------------------------------

@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("${battery}", 0.5),
        ("${count + 1}", 4),
        ("${flag}", True),
        ("${nothing}", None),
        ("${path}", [1, 2]),
        ("${pose.x}", 1.0),
        ("${ battery }", 0.5),
        ("${[count, name]}", [3, "bob"]),
    ],
)
def test_a_lone_substitution_returns_the_value_with_its_type(text: str, expected: Any) -> None:
    value = render(text)
    assert value == expected
    assert type(value) is type(expected)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("battery at ${battery * 100}%", "battery at 50.0%"),
        ("${name} has ${count} items", "bob has 3 items"),
        ("${count}${count}", "33"),
        ("flag=${flag}, none=${nothing}", "flag=True, none=None"),
        (" ${count}", " 3"),
        ("${count} ", "3 "),
        ("path ${path}", "path [1, 2]"),
    ],
)
def test_substitutions_inside_text_render_a_str_using_python_str(text: str, expected: str) -> None:
    assert render(text) == expected


def test_text_without_substitutions_is_returned_unchanged() -> None:
    template = compile_template("plain text with $dollars, {braces} and $ {spaced}")
    assert template.render({}) == "plain text with $dollars, {braces} and $ {spaced}"
    assert template.is_constant
    assert template.names == frozenset()
    assert compile_template("").render({}) == ""


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("$${x}", "${x}"),
        ("cost: $${count} is ${count}", "cost: ${count} is 3"),
        ("$${", "${"),
        ("${count}$${count}", "3${count}"),
        ("$$${count}", "$${count}"),
    ],
)
def test_double_dollar_brace_is_an_escape_for_a_literal_dollar_brace(
    text: str, expected: str
) -> None:
    assert render(text) == expected


def test_an_escaped_only_template_reads_no_names() -> None:
    template = compile_template("$${battery}")
    assert template.names == frozenset()
    assert template.is_constant


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("${ {'a': 1}['a'] }", 1),
        ('${ "}" }', "}"),
        ("${ '{' }", "{"),
        ("${ 'it\\'s' }", "it's"),
        ("${ {'k': {'n': 2}}['k']['n'] }", 2),
        ("<${ '}' + name }>", "<}bob>"),
        ('${ len("}}{") }', 3),
    ],
)
def test_braces_and_quotes_inside_an_expression_do_not_end_it(text: str, expected: Any) -> None:
    assert render(text) == expected


@pytest.mark.parametrize(
    ("text", "column"), [("${x", 0), ("abc ${x + 1", 4), ("${'}", 0), ("ok ${a} ${ {b }", 8)]
)
def test_an_unterminated_substitution_is_an_error_at_its_start(text: str, column: int) -> None:
    error = template_error(text)
    assert "unterminated '${'" in error.message
    assert error.column == column
    assert error.source == text


@pytest.mark.parametrize(
    ("text", "column", "problem"),
    [
        ("abc ${x + _y}", 10, "'_y'"),
        ("${a} and ${b.__class__}", 13, "'__class__'"),
        ("value: ${ eval('1') }", 10, "unknown function 'eval'"),
        ("x${}", 1, "empty"),
        ("é ${9 ** 9 ** 9}", 6, "4096 bits"),
    ],
)
def test_expression_errors_report_the_column_in_the_whole_text(
    text: str, column: int, problem: str
) -> None:
    error = template_error(text)
    assert problem in error.message
    assert error.column == column
    assert error.source == text
    assert str(error).endswith(f"at column {column + 1}")


@pytest.mark.parametrize("value", [None, 3, b"${x}", ["${x}"]])
def test_a_non_string_template_is_an_expression_error(value: Any) -> None:
    assert "must be a string" in template_error(value).message


def test_names_are_the_union_over_all_substitutions() -> None:
    template = compile_template("${msg.data} / ${limit} ${true}")
    assert template.names == frozenset({"msg", "limit"})
    assert not template.is_constant
    assert template.text == "${msg.data} / ${limit} ${true}"
    assert isinstance(template, Template)
    assert repr(template) == "Template('${msg.data} / ${limit} ${true}')"


def test_render_looks_names_up_in_local_before_env() -> None:
    template = compile_template("got ${msg.data} (limit ${limit})")
    local = {"msg": SimpleNamespace(data=7)}
    env = {"limit": 9, "msg": SimpleNamespace(data=0)}
    assert template.render(env, local) == "got 7 (limit 9)"
    assert compile_template("${msg.data}").render({}, local) == 7


def test_evaluation_problems_raise_evaluation_error() -> None:
    with pytest.raises(EvaluationError, match="name 'missing' is not defined"):
        render("value ${missing}")
    with pytest.raises(EvaluationError, match="ZeroDivisionError"):
        render("${count / 0}")


def test_a_value_that_cannot_become_text_raises_evaluation_error() -> None:
    class Unprintable:
        def __str__(self) -> str:
            raise RuntimeError("no text")

    with pytest.raises(EvaluationError, match="cannot be shown as text"):
        render("value: ${thing}", {"thing": Unprintable()})
    with pytest.raises(EvaluationError, match="cannot be shown as text"):
        render("big: ${n}", {"n": 10 ** 5000})


# --- compile_value --------------------------------------------------------------

def test_compile_value_renders_templates_inside_nested_dicts_and_lists() -> None:
    compiled = compile_value({
        "header": {"frame_id": "map"},
        "pose": {"position": {"x": "${pose.x + 1}", "y": "${pose.y}"}},
        "label": "robot ${name}",
        "tags": ["fixed", "${count}", ["${flag}"]],
        "pair": ("${count}", 5),
    })
    assert isinstance(compiled, CompiledValue)
    assert compiled.render(ENV) == {
        "header": {"frame_id": "map"},
        "pose": {"position": {"x": 2.0, "y": 2.0}},
        "label": "robot bob",
        "tags": ["fixed", 3, [True]],
        "pair": (3, 5),
    }
    assert compiled.names == frozenset({"pose", "name", "count", "flag"})
    assert not compiled.is_constant


def test_compile_value_builds_fresh_containers_but_shares_constant_parts() -> None:
    compiled = compile_value({"header": {"frame_id": "map"}, "data": ["${count}"], "k": [1, 2]})
    first, second = compiled.render(ENV), compiled.render(ENV)
    assert first is not second
    assert first["data"] is not second["data"]
    assert first["header"] is second["header"]
    assert first["k"] is second["k"]
    first["data"].append("changed")
    assert compiled.render(ENV)["data"] == [3]


def test_compile_value_keeps_dict_key_order() -> None:
    compiled = compile_value({"b": "${count}", "a": 1, "c": "${name}"})
    assert list(compiled.render(ENV)) == ["b", "a", "c"]


def test_a_fully_constant_value_is_rendered_once_and_shared() -> None:
    compiled = compile_value(
        {"a": [1, 2.5, None, True], "b": "text", "c": "$${x}", "d": "${1 + 2}"}
    )
    assert compiled.is_constant
    assert compiled.names == frozenset()
    value = compiled.render({})
    assert value == {"a": [1, 2.5, None, True], "b": "text", "c": "${x}", "d": 3}
    assert compiled.render({}) is value


@pytest.mark.parametrize("value", [None, 3, 2.5, True, "text", b"bytes", [], {}, ()])
def test_non_template_scalars_and_empty_containers_are_kept_as_constants(value: Any) -> None:
    compiled = compile_value(value)
    assert compiled.is_constant
    assert compiled.render({}) == value
    assert type(compiled.render({})) is type(value)


def test_a_lone_template_value_keeps_its_type() -> None:
    assert compile_value("${battery}").render(ENV) == 0.5
    assert compile_value(["${path}"]).render(ENV) == [[1, 2]]


def test_a_constant_template_that_fails_still_fails_when_rendered() -> None:
    compiled = compile_value({"x": "${1 / 0}"})
    with pytest.raises(EvaluationError):
        compiled.render({})


def test_compile_value_reports_template_errors_as_expression_errors() -> None:
    with pytest.raises(ExpressionError, match="'_private'") as info:
        compile_value({"a": [{"b": "x ${_private}"}]})
    assert info.value.source == "x ${_private}"
    assert info.value.column == 4


def test_compile_value_refuses_a_reference_cycle() -> None:
    cycle: list[Any] = ["${count}"]
    cycle.append(cycle)
    with pytest.raises(ExpressionError, match="cycle"):
        compile_value(cycle)


def test_compile_value_refuses_exponential_alias_expansion_quickly() -> None:
    # YAML aliases can share one list many times ("billion laughs").
    value: Any = ["${count}"] * 10
    for _ in range(9):
        value = [value] * 10
    started = time.perf_counter()
    with pytest.raises(ExpressionError, match="more than"):
        compile_value(value)
    assert time.perf_counter() - started < 2.0


# --- properties -----------------------------------------------------------------

_PIECES = ["${", "$${", "}", "{", "$", "'", '"', "x", " + ", "1", "\\"]


@settings(max_examples=300)
@given(st.text(max_size=60) | st.lists(st.sampled_from(_PIECES), max_size=12).map("".join))
def test_compiling_and_rendering_arbitrary_text_raises_only_the_documented_errors(
    text: str,
) -> None:
    try:
        template = compile_template(text)
    except ExpressionError:
        return
    try:
        template.render({"x": 1})
    except EvaluationError:
        pass


@given(st.text(alphabet=st.characters(exclude_characters="$", exclude_categories=("Cs",))))
def test_text_without_dollar_signs_renders_to_itself(text: str) -> None:
    assert compile_template(text).render({}) == text


@given(st.text(), st.characters(categories=("Cs",)), st.text())
def test_surrogate_text_with_a_lone_surrogate_is_refused_at_its_column(before: str, bad: str, after: str) -> None:
    text = before + bad + after
    with pytest.raises(ExpressionError, match="surrogate") as caught:
        compile_template(text)
    first = next(i for i, char in enumerate(text) if "\ud800" <= char <= "\udfff")
    assert caught.value.column == first
