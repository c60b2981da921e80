"""The BehaviorTree.CPP node kinds bt_ros adds (switch, if_then_else, while_do_else,
keep_running_until_failure, precondition, pre_post, script) and the SKIPPED status.

Each differential case is one tree written twice, as BT.CPP 4 XML and as bt_ros YAML
(the conditions translated by bt_ros.btcpp.script), whose leaves are scripted status
queues. A *plan* of steps ("tick", "halt", or (key, value) to write the blackboard
between ticks) runs on both engines; per step the root status, the leaves ticked and
the leaves halted (in order) and the watched blackboard keys must be equal. The
statuses of finished inner nodes are not compared (bt_ros keeps the last result,
BT.CPP resets to IDLE: README "Semantics").
"""
from __future__ import annotations

import importlib.util
import json
from typing import Any

import pytest

from bt_ros import RUNNING, Status, load_string
from bt_ros.btcpp.script import translate_condition, translate_script
from bt_ros.status import IDLE, SKIPPED

from engine_helpers import ScriptedBtcpp, load_errors

needs_btcpp = pytest.mark.skipif(
    importlib.util.find_spec("behaviortreepy") is None, reason="behaviortreepy (BehaviorTree.CPP 4.8) not installed"
)
Step = tuple[str, list[str], list[str], dict[str, Any]]


# -- the two engines ------------------------------------------------------------------

def run_btcpp(body: str, leaves: dict[str, str], plan: list[Any], blackboard: dict[str, Any],
              watch: tuple[str, ...] = ()) -> list[Step]:
    bt = ScriptedBtcpp({name: script.split() for name, script in leaves.items()},
                       sync=[name for name, script in leaves.items() if "R" not in script])
    factory, ticked, halted = bt.factory, bt.ticked, bt.halted
    tree = factory.create_tree_from_text(
        f'<root BTCPP_format="4"><BehaviorTree ID="Main">{body}</BehaviorTree></root>')
    board = tree.root_blackboard()
    def write(key: str, value: Any) -> None:
        (board.set_string if isinstance(value, str) else board.set_int)(key, value)

    for key, value in blackboard.items():
        write(key, value)
    rows: list[Step] = []
    for step in plan:
        ticked.clear()
        halted.clear()
        if step == "tick":
            status = tree.tick_exactly_once().name
        elif step == "halt":
            tree.halt_tree()
            status = "halt"
        else:
            write(*step)
            continue
        values = {}
        for key in watch:
            try:
                values[key] = board.get_double(key)
            except Exception:  # noqa: BLE001 - not written (yet)
                values[key] = None
        rows.append((status, list(ticked), list(halted), values))
    return rows


def run_bt_ros(root: str, leaves: dict[str, str], plan: list[Any], blackboard: dict[str, Any],
               watch: tuple[str, ...] = ()) -> list[Step]:
    tree = load_string(f"blackboard: {json.dumps(blackboard)}\nroot: {root}\n")
    tree.bind()
    rows: list[Step] = []
    for step in plan:
        ticked: list[str] = []
        halted: list[str] = []
        with tree.traced(on_tick=lambda n, into=ticked: into.append(n.name),
                         on_halt=lambda n, into=halted: into.append(n.name)):
            if step == "tick":
                result = tree.tick()
                assert isinstance(result, Status) and result is not IDLE
                status = result.name
            elif step == "halt":
                tree.halt()
                status = "halt"
            else:
                tree.blackboard.set(*step)
                continue
        for node in tree.nodes:  # the engine-wide invariant, and SKIPPED is never kept
            assert node.status is not SKIPPED, node.path
            if node.status is not RUNNING:
                assert all(c.status is not RUNNING for c in node.children), node.path
        values = {key: tree.blackboard.data.get(key) for key in watch}
        rows.append((status, [n for n in ticked if n in leaves], [n for n in halted if n in leaves], values))
    return rows


# -- tree builders: the same tree in both forms ---------------------------------------

def q(name: str, **attrs: str) -> tuple[str, str]:
    """A scripted leaf; ``attrs`` are BT.CPP pre/post-condition attributes (``_skipIf``...)."""
    xml_attrs = "".join(f' {k}="{_xml(v)}"' for k, v in attrs.items())
    yaml = "{status_queue: {name: " + name + ", queue: [@" + name + "]}}"  # compare() fills the queue
    return f'<Q_{name} name="{name}"{xml_attrs}/>', pre_post(yaml, attrs)


_PRE = {"_failureIf": "failure_if", "_successIf": "success_if", "_skipIf": "skip_if", "_while": "while"}
_POST = {"_onSuccess": "on_success", "_onFailure": "on_failure", "_post": "post", "_onHalted": "on_halted"}


def pre_post(child_yaml: str, attrs: dict[str, str]) -> str:
    if not attrs:
        return child_yaml
    fields: dict[str, Any] = {}
    for attr, text in attrs.items():
        if attr in _PRE:
            fields[_PRE[attr]] = translate_condition(text)
        else:
            fields[_POST[attr]] = [{key: value} for key, value in translate_script(text)]
    return "{pre_post: {" + ", ".join(f"{k}: {json.dumps(v)}" for k, v in fields.items()) + f", child: {child_yaml}}}}}"


def _xml(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def node(xml_kind: str, yaml_kind: str, *children: tuple[str, str], xml_attrs: str = "",
         yaml_fields: str = "") -> tuple[str, str]:
    xml = f"<{xml_kind}{xml_attrs}>" + "".join(c[0] for c in children) + f"</{xml_kind}>"
    kids = ", ".join(c[1] for c in children)
    if yaml_kind in DECORATORS:
        body = (yaml_fields + ", " if yaml_fields else "") + f"child: {kids}"
    else:
        body = (yaml_fields + ", " if yaml_fields else "") + f"children: [{kids}]"
    return xml, "{" + yaml_kind + ": {" + body + "}}"


DECORATORS = {"keep_running_until_failure", "precondition", "inverter", "force_success", "force_failure", "retry",
              "repeat"}
STATUS_NAMES = {"S": "SUCCESS", "F": "FAILURE", "R": "RUNNING"}


def compare(tree: tuple[str, str], leaves: dict[str, str], plan: list[Any],
            blackboard: dict[str, Any] | None = None, watch: tuple[str, ...] = ()) -> list[Step]:
    xml, yaml = tree
    for name, script in leaves.items():
        yaml = yaml.replace("@" + name + "]", ", ".join(STATUS_NAMES[c] for c in script.split()) + "]")
    board = blackboard or {}
    theirs = run_btcpp(xml, leaves, plan, board, watch)
    ours = run_bt_ros(yaml, leaves, plan, board, watch)
    for index, (a, b) in enumerate(zip(theirs, ours)):
        assert a == b, f"step {index + 1}: BT.CPP {a} != bt_ros {b}\nXML: {xml}\nYAML: {yaml}"
    return ours


# -- differential cases ------------------------------------------------------------------

TICKS = ["tick"] * 5


@needs_btcpp
@pytest.mark.parametrize("variable", [0, 1, 2, 7])  # 0 and 7 match no case: the default
def test_switch_matches_btcpp_and_halts_the_running_case_when_the_variable_changes(variable):
    tree = node("Switch3", "switch", q("a", ), q("b"), q("c"), q("d"),
                xml_attrs=' variable="{v}" case_1="1" case_2="2" case_3="3"',
                yaml_fields='variable: v, cases: ["1", 2, 3.0]')
    plan = ["tick", ("v", str(variable)), "tick", ("v", "3"), "tick", "tick", "halt", "tick"]
    rows = compare(tree, {"a": "R", "b": "R S", "c": "R R F", "d": "R"}, plan, {"v": "1"})
    assert rows[0][1] == ["a"]


@needs_btcpp
def test_switch_without_the_variable_on_the_blackboard_ticks_the_default():
    tree = node("Switch2", "switch", q("a"), q("b"), q("d"),
                xml_attrs=' variable="{missing}" case_1="1" case_2="2"',
                yaml_fields='variable: missing, cases: [1, 2]')
    assert compare(tree, {"a": "S", "b": "S", "d": "F"}, ["tick"])[0] == ("FAILURE", ["d"], [], {})


@needs_btcpp
@pytest.mark.parametrize("condition, branches", [
    ("S", 2), ("F", 2), ("S", 3), ("F", 3), ("R S", 2), ("R S", 3), ("R F", 3),
    # ("R F", 2) differs: BT.CPP 4.8 does not reset a failed asynchronous condition there,
    # so it never ticks it again; bt_ros does (README, differences).
])
def test_if_then_else_ticks_the_condition_once_per_activation(condition, branches):
    children = [q("c"), q("t"), q("e")][:branches]
    tree = node("IfThenElse", "if_then_else", *children)
    compare(tree, {"c": condition, "t": "R S", "e": "R R F"}, TICKS + ["halt", "tick", "tick"])


@needs_btcpp
@pytest.mark.parametrize("condition", ["S S F F S", "F S S F F", "S F S"])  # synchronous conditions
@pytest.mark.parametrize("branches", [2, 3])
def test_while_do_else_re_checks_the_condition_every_tick_and_halts_the_other_branch(condition, branches):
    children = [q("c"), q("d"), q("e")][:branches]
    tree = node("WhileDoElse", "while_do_else", *children)
    compare(tree, {"c": condition, "d": "R", "e": "R"}, TICKS + ["halt", "tick"])


@needs_btcpp
@pytest.mark.parametrize("script", ["S S F", "R S R F", "F"])
def test_keep_running_until_failure_runs_the_child_again_after_each_success(script):
    tree = node("KeepRunningUntilFailure", "keep_running_until_failure", q("a"))
    compare(tree, {"a": script}, TICKS)


@needs_btcpp
@pytest.mark.parametrize("otherwise", ["FAILURE", "SUCCESS", "RUNNING", "SKIPPED"])
def test_precondition_checks_once_then_follows_the_running_child(otherwise):
    inner = node("Precondition", "precondition", q("a"),
                 xml_attrs=f' if="x == 1" else="{otherwise}"',
                 yaml_fields=f'if: {json.dumps(translate_condition("x == 1"))}, else: {otherwise}')
    tree = node("Sequence", "sequence", inner, q("b"))
    plan = ["tick", ("x", 0), "tick", "tick", "tick", ("x", 1), "tick", "tick"]
    compare(tree, {"a": "R R S", "b": "S"}, plan, {"x": 1})


@needs_btcpp
def test_precondition_btcpp_mode_goes_on_after_a_halt_without_checking_like_btcpp():
    def tree(btcpp: bool) -> tuple[str, str]:
        return node("Precondition", "precondition", q("a"), xml_attrs=' if="x == 1"',
                    yaml_fields=f'if: "x == 1", btcpp: {json.dumps(btcpp)}')
    plan = ["tick", ("x", 0), "halt", "tick"]
    rows = compare(tree(True), {"a": "R S"}, plan, {"x": 1})
    assert rows[-1] == ("SUCCESS", ["a"], [], {})  # started without the condition holding
    ours = run_bt_ros(tree(False)[1].replace("@a]", "RUNNING, SUCCESS]"), {"a": "R S"}, plan, {"x": 1})
    assert ours[-1] == ("FAILURE", [], [], {})  # bt_ros by default checks again


@needs_btcpp
@pytest.mark.parametrize("control", [("Sequence", "sequence"), ("Fallback", "fallback"),
                                     ("ReactiveSequence", "reactive_sequence"),
                                     ("ReactiveFallback", "reactive_fallback"),
                                     ("SequenceWithMemory", "sequence_with_memory", "btcpp: true")])
@pytest.mark.parametrize("skips", [(1, 1, 1), (1, 0, 1), (0, 1, 0), (1, 1, 0)])
def test_skipped_children_are_not_counted_and_all_skipped_is_skipped(control, skips):
    leaves = [q(n, _skipIf=f"s{n} == 1") for n in "abc"]
    tree = node(*control[:2], *leaves, yaml_fields=control[2] if len(control) > 2 else "")
    blackboard = {f"s{n}": flag for n, flag in zip("abc", skips)}
    plan = ["tick", "tick", ("sa", 0), "tick", ("sb", 0), "tick", ("sc", 0), "tick", "tick"]
    compare(tree, {"a": "S F", "b": "R F S", "c": "R S"}, plan, blackboard)


@needs_btcpp
@pytest.mark.parametrize("thresholds", [("", ""), (' success_count="1" failure_count="1"', "success_threshold: 1, failure_threshold: 1"),
                                        (' success_count="2" failure_count="1"', "success_threshold: 2, failure_threshold: 1")])
@pytest.mark.parametrize("skips", [(1, 1, 1), (1, 0, 0), (0, 1, 1)])
def test_parallel_skipped_children_count_as_successes_only_for_success_all(thresholds, skips):
    leaves = [q(n, _skipIf=f"s{n} == 1") for n in "abc"]
    tree = node("Parallel", "parallel", *leaves, xml_attrs=thresholds[0], yaml_fields=thresholds[1])
    blackboard = {f"s{n}": flag for n, flag in zip("abc", skips)}
    compare(tree, {"a": "R S", "b": "R R S", "c": "R F"}, ["tick", ("sa", 0), "tick", "tick", "tick"], blackboard)


@needs_btcpp
@pytest.mark.parametrize("decorator", [
    ("Inverter", "inverter"), ("ForceSuccess", "force_success"), ("ForceFailure", "force_failure"),
    ("KeepRunningUntilFailure", "keep_running_until_failure"),
    ("Repeat", "repeat", ' num_cycles="2"', "count: 2, btcpp: true"),
    ("RetryUntilSuccessful", "retry", ' num_attempts="2"', "attempts: 2, btcpp: true"),
])
def test_decorators_pass_a_skipped_child_up(decorator):
    xml_attrs, yaml_fields = decorator[2:] if len(decorator) > 2 else ("", "")
    inner = node(*decorator[:2], q("a", _skipIf="x == 1"), xml_attrs=xml_attrs, yaml_fields=yaml_fields)
    tree = node("Sequence", "sequence", inner, q("b"))
    compare(tree, {"a": "S", "b": "S"}, ["tick", ("x", 0), "tick", "tick"], {"x": 1})


@needs_btcpp
def test_while_halts_the_running_node_when_false_and_runs_on_halted():
    a = q("a", _while="x == 1", _onHalted="h := h + 10", _onSuccess="n := n + 1")
    tree = node("Sequence", "sequence", a, q("b"))
    plan = ["tick", "tick", ("x", 0), "tick", "tick", ("x", 1), "tick", "tick", "tick"]
    rows = compare(tree, {"a": "R R R S", "b": "R S"}, plan, {"x": 1, "h": 0, "n": 0}, watch=("h", "n"))
    assert rows[2] == ("RUNNING", ["b"], ["a"], {"h": 10, "n": 0})


@needs_btcpp
def test_failure_if_success_if_and_the_post_scripts_in_btcpp_order():
    a = q("a", _failureIf="f == 1", _successIf="s == 1", _onSuccess="ok := ok + 1",
          _onFailure="ko := ko + 1", _post="all := all + 1")
    tree = node("ReactiveFallback", "reactive_fallback", a, q("z"))
    plan = ["tick", ("s", 1), "tick", ("f", 1), "tick", ("f", 0), ("s", 0), "tick", "tick", "tick"]
    compare(tree, {"a": "R F S", "z": "F"}, plan, {"f": 0, "s": 0, "ok": 0, "ko": 0, "all": 0},
            watch=("ok", "ko", "all"))


@needs_btcpp
def test_script_assignments_see_each_other_like_a_btcpp_script():
    code = "a := x * 2; b := a + 1; x += b; c = 5"
    xml = f'<Sequence><Script code="{_xml(code)}"/><Q_q name="q"/></Sequence>'
    steps = [{key: value} for key, value in translate_script(code)]
    yaml = "{sequence: [{script: {steps: " + json.dumps(steps) + "}}, {status_queue: {name: q, queue: [SUCCESS]}}]}"
    rows = compare((xml, yaml), {"q": "S"}, ["tick", "tick"], {"x": 3, "c": 0}, watch=("a", "b", "x", "c"))
    assert rows[0][3] == {"a": 6, "b": 7, "x": 10, "c": 5}


# -- YAML form and positioned errors ------------------------------------------------------

def test_script_kind_fails_with_the_reason_and_keeps_the_earlier_steps():
    tree = load_string('root: {script: {steps: [{a: "1"}, {b: "missing + 1"}, {c: "2"}]}}\n')
    tree.bind()
    assert tree.tick().name == "FAILURE"
    assert tree.blackboard.data == {"a": 1}
    assert "cannot set 'b'" in tree.root.reason and "missing" in tree.root.reason


def test_a_root_whose_children_are_all_skipped_returns_skipped_and_stays_idle():
    tree = load_string('root: {sequence: [{pre_post: {skip_if: "true", child: {always_failure: {}}}}]}\n')
    tree.bind()
    assert tree.tick() is SKIPPED
    assert tree.root.status is IDLE and all(s is IDLE for s in tree.statuses().values())
    assert "skip_if true" in tree.root.children[0].details()


@pytest.mark.parametrize("text, where, message", [
    ('root: {switch: {variable: v, cases: [1, 2], children: [{always_success: {}}, {always_success: {}}]}}',
     "1:8", "needs 3 children"),
    ('root: {switch: {variable: v, cases: [], children: [{always_success: {}}]}}', "1:37", "non-empty list"),
    ('root: {if_then_else: [{always_success: {}}]}', "1:8", "2 or 3 children"),
    ('root: {while_do_else: [{always_success: {}}, {always_success: {}}, {always_success: {}}, {always_success: {}}]}',
     "1:8", "2 or 3 children (condition, do, optional else)"),
    ('root: {precondition: {if: "x >", child: {always_success: {}}}}', "1:31", "syntax error"),
    ('root: {precondition: {if: "true", else: MAYBE, child: {always_success: {}}}}', "1:41", "not one of"),
    ('root: {pre_post: {child: {always_success: {}}}}', "1:8", "at least one of"),
    ('root: {pre_post: {on_success: [{_x: "1"}], child: {always_success: {}}}}', "1:31", "not a valid blackboard key"),
    ('root: {script: {steps: [{a: "1", b: "2"}]}}', "1:24", "step 1: expected one"),
    ('root: {script: {steps: [{a: "1 +"}]}}', "1:24", "step 1 ('a')"),
])
def test_bad_new_kinds_are_load_errors_at_their_position(text, where, message):
    errors = load_errors(text + "\n")
    assert any(message in e.message and f"{e.line}:{e.column}" == where for e in errors), \
        [(e.line, e.column, e.message) for e in errors]


def test_script_steps_reads_are_checked_but_keys_written_earlier_are_known():
    tree = load_string('root: {sequence: [{script: {steps: [{a: "1"}, {b: "a + c"}]}}, {check: "b > a"}]}\n')
    warned = [w.message for w in tree.warnings]
    assert any("reads 'c'" in w for w in warned), warned  # c: on no blackboard, written by no node
    assert not any("reads 'a'" in w or "reads 'b'" in w for w in warned), warned


def test_pre_post_writes_are_known_to_the_loader():
    tree = load_string('root: {sequence: [{pre_post: {post: [{n: "1"}], child: {always_success: {}}}}, '
                       '{check: "n == 1"}]}\n')
    assert not tree.warnings
    tree.bind()
    assert tree.tick().name == "SUCCESS" and tree.blackboard.data == {"n": 1}


@pytest.mark.parametrize("text, details", [
    ('{switch: {variable: mode, cases: [dock, 2], children: [{always_success: {}}, {always_success: {}}, '
     '{always_failure: {}}]}}', "mode: 'dock', 2, default"),
    ("{if_then_else: [{always_success: {}}, {always_success: {}}]}", ""),
    ("{while_do_else: [{always_success: {}}, {always_success: {}}, {always_failure: {}}]}", ""),
    ("{keep_running_until_failure: {child: {always_failure: {}}}}", ""),
    ('{precondition: {if: "mode == 1", else: SKIPPED, child: {always_success: {}}}}', "if mode == 1, else SKIPPED"),
    ('{pre_post: {while: "mode", on_halted: [{h: "1"}], post: [{n: "2"}, {m: "n"}], child: {always_success: {}}}}',
     "while mode; post: n = 2; m = n; on_halted: h = 1"),
    ('{script: {steps: [{a: "1"}, {b: true}]}}', "a = 1; b = True"),
])
def test_each_new_kind_loads_from_yaml_and_describes_itself(text, details):
    tree = load_string(f"blackboard: {{mode: 1}}\nroot: {text}\n")
    assert tree.root.details() == details
    tree.bind()
    assert tree.tick() in (Status.SUCCESS, Status.FAILURE, Status.RUNNING, SKIPPED)
