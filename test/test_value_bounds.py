"""Bounded values (issue 8 item 7) and unencodable text (item 2).

A tree can feed a value back into itself each tick; every value an expression
builds and every blackboard write is bounded (bt_ros.bounds), and crossing a bound
is a FAILURE naming the key and the limit, in a few ticks, never a MemoryError or
a hang. Printing and comparing values is bounded too. Lone surrogates (which no
UTF-8 publisher or logger accepts) are refused where tree files can make them.
"""
from __future__ import annotations

import time

import pytest

from bt_ros import FAILURE, SUCCESS
from bt_ros.blackboard import Blackboard, BlackboardValueError
from bt_ros.bounds import MAX_INT_BITS, MAX_ITEMS, MAX_NESTING, MAX_TEXT_LENGTH, expanded_items, value_problem
from bt_ros.expressions import EvaluationError, ExpressionError, compile_expression
from bt_ros.templates import MAX_LOG_LENGTH, compile_template, compile_value, shown

from engine_helpers import Harness, control, decorator, leaf, load_errors


def shared_nest(levels: int) -> list:
    """``[w, w]`` nested ``levels`` deep: 2**levels leaves in a few objects."""
    w: list = [1]
    for _ in range(levels):
        w = [w, w]
    return w


def failure_of(h: Harness, name: str) -> str:
    """The reason of the node that failed first (its parents fail because of it)."""
    node = h.node(name)
    assert node.status is FAILURE, f"{name} is {node.status.name}"
    return node.reason or ""


def run_until_done(h: Harness, most: int) -> int:
    for i in range(1, most + 1):
        if h.tick().split()[0] != "R":
            return i
    raise AssertionError(f"still RUNNING after {most} ticks")


def forever(child: str) -> str:
    return decorator("repeat", "again", child, count=-1)


class Lines:
    """A logger that keeps what it is given."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, text: str) -> None:
        self.lines.append(text)

    debug = warning = error = info


# --- item 7: growth across ticks ---------------------------------------------------

def test_growth_string_doubling_under_repeat_fails_at_the_text_limit():
    h = Harness(forever(leaf("set", "grow", values={"s": "s + s"})), blackboard={"s": "ab"})
    started = time.monotonic()
    ticks = run_until_done(h, 40)
    assert time.monotonic() - started < 5
    assert h.status is FAILURE
    reason = failure_of(h, "grow")
    assert "'s'" in reason and f"{MAX_TEXT_LENGTH:,}" in reason and "1,048,576 characters" in reason
    assert len(h.tree.blackboard["s"]) == 2 ** ticks  # the last good value is kept
    assert len(h.tree.blackboard["s"]) <= MAX_TEXT_LENGTH


def test_growth_nested_list_under_repeat_fails_at_the_item_limit():
    h = Harness(forever(leaf("set", "nest", values={"w": "[w, w]"})), blackboard={"w": [1]})
    started = time.monotonic()
    run_until_done(h, 40)
    assert time.monotonic() - started < 5
    reason = failure_of(h, "nest")
    assert "'w'" in reason and f"{MAX_ITEMS:,}" in reason and "items" in reason
    assert expanded_items(h.tree.blackboard["w"]) is not None


def test_growth_nested_list_then_log_and_compare_finish_quickly():
    # the tree: 40 rounds of w = [w, w], then log ${w} and compare w == w
    root = control(
        "sequence", "main",
        decorator("repeat", "rounds", leaf("set", "nest", values={"w": "[w, w]"}), count=40),
        leaf("log", "show", message="${w}"),
        leaf("check", "same", expr="w == w"),
    )
    h = Harness(root, blackboard={"w": [1]})
    started = time.monotonic()
    run_until_done(h, 60)
    assert time.monotonic() - started < 5
    assert "items" in failure_of(h, "nest")


def test_growth_integer_doubling_fails_at_the_bit_limit():
    h = Harness(forever(leaf("set", "grow", values={"n": "n + n"})), blackboard={"n": 1})
    run_until_done(h, MAX_INT_BITS + 10)
    reason = failure_of(h, "grow")
    assert f"{MAX_INT_BITS + 1:,} bits" in reason and f"{MAX_INT_BITS:,}" in reason


def test_growth_nesting_one_level_per_tick_fails_at_the_depth_limit():
    h = Harness(forever(leaf("set", "wrap", values={"w": "[w]"})), blackboard={"w": 0})
    ticks = run_until_done(h, 3 * MAX_NESTING)
    assert MAX_NESTING - 2 <= ticks <= MAX_NESTING + 2
    assert f"deeper than {MAX_NESTING}" in failure_of(h, "wrap")


def test_growth_list_concatenation_fails_at_the_item_limit():
    h = Harness(forever(leaf("set", "grow", values={"l": "l + l"})), blackboard={"l": [1, 2, 3]})
    run_until_done(h, 40)
    assert f"{MAX_ITEMS:,}" in failure_of(h, "grow")
    assert len(h.tree.blackboard["l"]) <= MAX_ITEMS


def test_growth_set_with_several_values_writes_none_when_one_is_refused():
    h = Harness(
        leaf("set", "two", values={"a": "a + 1", "s": "s + s"}),
        blackboard={"a": 0, "s": "x" * 600_000},
    )
    assert h.tick() == "F"
    assert h.tree.blackboard["a"] == 0  # not written either
    assert "'s'" in failure_of(h, "two")


def test_growth_expression_results_are_bounded_when_built():
    big = "x" * 600_000
    with pytest.raises(EvaluationError, match="1,200,000 characters; the limit is 1,000,000"):
        compile_expression("s + s").evaluate({"s": big})
    half = list(range(MAX_ITEMS // 2 + 1))
    for source in ("[l, l]", "(l, l)", "{'a': l, 'b': l}", "l + l"):
        with pytest.raises(EvaluationError, match=f"the limit is {MAX_ITEMS:,}"):
            compile_expression(source).evaluate({"l": half})
    # ordinary values are untouched
    assert compile_expression("[a, a] + [b]").evaluate({"a": [1, 2], "b": "c"}) == [[1, 2], [1, 2], "c"]
    assert compile_expression("s + '!'").evaluate({"s": "hi"}) == "hi!"


def test_growth_comparisons_of_huge_shared_structures_are_refused():
    env = {"w": shared_nest(40), "v": shared_nest(40), "small": [1]}
    env["both"] = [env["w"], env["small"]]
    started = time.monotonic()
    for source in ("w == v", "w != v", "w < v", "w in [v]", "w in {'k': 1}", "[w] == [v]"):
        with pytest.raises(EvaluationError, match=f"{MAX_ITEMS:,}"):
            compile_expression(source).evaluate(env)
    # one small side bounds the work, so these are answered
    assert compile_expression("w == small").evaluate(env) is False
    assert compile_expression("small in both").evaluate(env) is True
    assert time.monotonic() - started < 2


def test_growth_check_of_a_huge_comparison_fails_with_a_reason():
    h = Harness(leaf("check", "same", expr="w == v"), blackboard={"w": 0, "v": 0})
    h.tree.blackboard.data.update(w=shared_nest(40), v=shared_nest(40))  # as a plugin could
    assert h.tick() == "F"
    assert "comparison" in failure_of(h, "same")


def test_growth_log_of_a_huge_shared_value_is_cut_and_says_so():
    h = Harness(leaf("log", "show", message="w = ${w}"), blackboard={"w": 0})
    lines = Lines()
    h.tree.bind(clock=h.clock, logger=lines)
    h.tree.blackboard.data["w"] = shared_nest(40)  # bypassing set, as a plugin could
    started = time.monotonic()
    assert h.tick() == "S"
    assert time.monotonic() - started < 2
    (text,) = lines.lines
    assert text.startswith("w = [[[[")
    assert len(text) < MAX_LOG_LENGTH + 100
    assert f"… [cut at {MAX_LOG_LENGTH:,} of more than {MAX_LOG_LENGTH:,} characters]" in text


def test_growth_log_of_a_long_string_is_cut_with_its_length():
    h = Harness(leaf("log", "show", message="${s}"), blackboard={"s": "y" * 50_000})
    lines = Lines()
    h.tree.bind(clock=h.clock, logger=lines)
    assert h.tick() == "S"
    assert lines.lines[0].endswith(f"… [cut at {MAX_LOG_LENGTH:,} of 50,000 characters]")


def test_growth_templates_render_at_most_the_text_limit():
    template = compile_template("a ${w} b")
    text = template.render({"w": shared_nest(40)})
    assert len(text) < MAX_TEXT_LENGTH + 100 and text.endswith("characters]")
    assert compile_template("${x}!").render_text({"x": "abcdef"}, limit=3) == "abc… [cut at 3 of 7 characters]"


@pytest.mark.parametrize("value", [
    [1, (2,), {"a": {1, 2}}, set(), frozenset({3}), "x", None, 1.5, True, ()],
    {"k": [[], [[]]], 2: "v"},
    (("a",),),
])
def test_growth_shown_is_str_for_ordinary_values(value):
    assert shown(value) == str(value)
    assert shown(value, 5) == str(value)[:5] + f"… [cut at 5 of {len(str(value)):,} characters]"


def test_growth_blackboard_writes_are_bounded_and_atomic():
    bb = Blackboard({"a": 1})
    with pytest.raises(BlackboardValueError, match=r"value of 's' would be 1,000,001 characters; the limit is 1,000,000"):
        bb.set("s", "x" * (MAX_TEXT_LENGTH + 1))
    with pytest.raises(BlackboardValueError, match="'w'"):
        bb.update({"a": 2, "w": shared_nest(20)})
    assert dict(bb.data) == {"a": 1} and bb.revision == 0
    bb.update({"a": 2, "w": shared_nest(10)})
    assert bb["a"] == 2 and bb.revision == 1
    with pytest.raises(ValueError, match="initial blackboard value of 'n'"):
        Blackboard({"n": 2 ** 5000})


def test_growth_bounds_measure_cheaply():
    started = time.monotonic()
    assert "items" in (value_problem(shared_nest(60)) or "")
    assert expanded_items(shared_nest(60)) is None
    assert value_problem(list(range(MAX_ITEMS))) is None
    assert "items" in (value_problem(list(range(MAX_ITEMS + 1))) or "")
    cycle: list = []
    cycle.append(cycle)
    assert "contains itself" in (value_problem(cycle) or "")
    assert time.monotonic() - started < 2


# --- item 2: lone surrogates ---------------------------------------------------------

def test_surrogate_escape_in_an_expression_is_a_load_error_with_a_position():
    errors = load_errors("""\
        root:
          set: {values: {s: "'ok' + '\\\\ud800'"}}
        """)
    (error,) = errors
    assert "surrogate" in error.message and "U+D800" in error.message
    assert error.line == 2
    with pytest.raises(ExpressionError) as caught:
        compile_expression("'ok' + '\\ud800'")
    assert caught.value.column == 7
    with pytest.raises(ExpressionError, match="surrogate") as caught:  # a raw one in the source
        compile_expression("x == '\udc01'")
    assert caught.value.column == 6


def test_surrogate_escape_in_a_log_message_is_a_load_error():
    (error,) = load_errors("root: {log: {message: \"${'\\\\udc00'}\"}}\n")
    assert "surrogate" in error.message and "U+DC00" in error.message
    assert error.line == 1
    # a raw surrogate in the text itself (a YAML "\ud800" escape, or a Python caller)
    with pytest.raises(ExpressionError, match="surrogate") as caught:
        compile_template("text \ud800 here")
    assert caught.value.column == 5


def test_surrogate_in_message_field_values_is_refused_when_compiled():
    with pytest.raises(ExpressionError, match="surrogate"):
        compile_value({"data": "a\ud800"})
    with pytest.raises(ExpressionError, match="surrogate"):
        compile_value({"a\udfff": 1})
    assert compile_value({"data": "é ✓ 😀"}).render({}) == {"data": "é ✓ 😀"}


def test_surrogate_values_are_refused_by_the_blackboard():
    bb = Blackboard()
    with pytest.raises(BlackboardValueError, match="surrogate"):
        bb.set("s", "\ud800")
    with pytest.raises(BlackboardValueError, match="surrogate"):
        bb.update({"l": ["fine", {"k": "bad\udc00"}]})
    assert "s" not in bb and "l" not in bb
    bb.set("s", "😀")  # a real astral character is fine


def test_surrogate_on_the_blackboard_is_logged_escaped_not_raised():
    h = Harness(leaf("log", "show", message="got ${s}"), blackboard={"s": ""})
    lines = Lines()
    h.tree.bind(clock=h.clock, logger=lines)
    h.tree.blackboard.data["s"] = "a\ud800b"  # bypassing set, as a plugin could
    assert h.tick() == "S"
    assert lines.lines == ["got a\\ud800b"]
    lines.lines[0].encode("utf-8")


def test_surrogate_in_the_initial_blackboard_is_refused_at_load():
    # yaml_source refuses the YAML escape itself; Blackboard refuses what gets past it
    (error,) = load_errors('blackboard: {s: "\\ud800"}\nroot: {always_success: {}}\n')
    assert error.line == 1
    with pytest.raises(ValueError, match="initial blackboard value of 's' holds a lone surrogate"):
        Blackboard({"s": ["\udbff"]})


def test_growth_ordinary_trees_are_unaffected():
    h = Harness(
        control("sequence", "main",
                leaf("set", "init", values={"path": "[]", "n": "0"}),
                decorator("repeat", "loop", leaf("set", "add", values={"path": "path + [n]", "n": "n + 1"}), count=50),
                leaf("check", "done", expr="len(path) == 50 and path[-1] == 49")),
        blackboard={"path": [], "n": 0},
    )
    assert run_until_done(h, 200) and h.status is SUCCESS


# --- the ROS store path: values from messages go through the same blackboard bound ---

def test_growth_ros_store_of_an_oversized_message_field_fails_the_leaf():
    pytest.importorskip("rclpy")
    from std_msgs.msg import String

    from ros_helpers import RosHarness
    tree = """
root:
  wait_for: {name: take, topic: text, type: std_msgs/msg/String, expr: "len(msg.data) > 0", store: {big: msg.data}, timeout: 10}
"""
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        node = h.tree.by_path["take"]
        h.spin_until(lambda: node.status.name == "RUNNING", 5.0)
        pub = h.peer.create_publisher(String, "text", 10)
        text = "z" * (MAX_TEXT_LENGTH + 5)

        def ended() -> bool:
            pub.publish(String(data=text))
            h.spin(0.05)
            return h.bt.state.runs >= 1

        h.spin_until(ended, 10.0)
        assert h.tree.root.status is FAILURE
        assert f"value of 'big' would be {MAX_TEXT_LENGTH + 5:,} characters; the limit is {MAX_TEXT_LENGTH:,}" in node.reason
        assert "big" not in h.tree.blackboard


def test_growth_bounds_remember_a_big_value_only_while_its_length_is_unchanged():
    big = list(range(MAX_ITEMS - 10))
    assert value_problem(big) is None
    assert value_problem([big]) is None  # the inner list is not walked again
    big.extend(range(20))  # mutated in place (only Python code can do that)
    assert "items" in (value_problem(big) or "")
    assert "items" in (value_problem([big]) or "")
