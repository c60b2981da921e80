"""BehaviorTree.CPP v4 XML trees load into bt_ros (bt_ros.btcpp): built-ins with their
ports, SubTree blackboard remapping, includes, TreeNodesModel, node libraries, every
refusal positioned at file:line:column, and the example tree end to end against the
simulated robot through a real bt_executor subprocess."""
from __future__ import annotations

import io
import os
import time
from contextlib import redirect_stdout

import pytest

from bt_ros import FAILURE, RUNNING, SUCCESS, ManualClock, TreeLoadError, load_file, load_string
from bt_ros.btcpp import mapping
from bt_ros.btcpp.importer import xml_document
from bt_ros.btcpp.library import BUNDLED_DIR, parse_library
from bt_ros.loader import LoadLimits
from bt_ros.registry import default_registry

from conftest import REPO
from ros_helpers import ExecutorProcess, RosHarness, SimInThread

EXAMPLE = os.path.join(REPO, "trees", "btcpp", "pick_place.xml")


def xml(body: str, main: str | None = "Main", fmt: str = "4") -> str:
    attr = f' main_tree_to_execute="{main}"' if main else ""
    return f'<root BTCPP_format="{fmt}"{attr}>\n{body}\n</root>\n'


def tree_of(body: str, **kwargs):
    return load_string(xml(body, **kwargs), filename="t.xml")


def errors_of(text: str, filename: str = "t.xml", **limits) -> list[str]:
    with pytest.raises(TreeLoadError) as info:
        load_string(text, filename=filename, limits=LoadLimits(**limits))
    return [str(d) for d in info.value.errors]


def where(text: str, needle: str, offset: int = 0) -> str:
    """'line:column' (1-based) of ``needle`` (+ offset characters) in ``text``."""
    at = text.index(needle) + offset
    line = text.count("\n", 0, at) + 1
    return f"{line}:{at - (text.rfind(chr(10), 0, at) + 1) + 1}"


def run(tree, ticks: int = 50, period: float = 0.1):
    clock = ManualClock()
    tree.bind(clock=clock)
    statuses = []
    for _ in range(ticks):
        statuses.append(tree.tick())
        if statuses[-1] is not RUNNING:
            break
        clock.advance(period)
    return statuses


# -- the mapping table agrees with BehaviorTree.CPP 4.8 itself ---------------------------

def _value_for(port: mapping.Port) -> str:
    return {"int": "2", "unsigned int": "10", "bool": "true", "NodeStatus": "FAILURE"}.get(port.type, "{x}")


def test_every_builtin_port_list_is_what_behaviortree_cpp_accepts_and_nothing_more():
    bt = pytest.importorskip("behaviortreepy")
    checked = 0
    for node_id, builtin in mapping.BUILTINS.items():
        if builtin.category == "subtree":
            continue
        n_children = {"control": 2, "decorator": 1}.get(builtin.category, 0)
        if node_id.startswith("Switch"):
            n_children = int(node_id[-1]) + 1
        if node_id in ("IfThenElse", "WhileDoElse"):
            n_children = 3
        values = {p.name: _value_for(p) for p in builtin.ports}
        if node_id in ("Script", "ScriptCondition"):
            values["code"] = "x := 1" if node_id == "Script" else "true"
        if node_id == "Precondition":
            values["if"] = "true"
        if node_id.startswith("Loop"):
            values.update(queue="{q}", value="{v}")
        for bogus in (False, True):
            attrs = " ".join(f'{k}="{v}"' for k, v in values.items()) + (' nonsense_port="1"' if bogus else "")
            kids = "<AlwaysSuccess/>" * n_children
            text = f'<root BTCPP_format="4"><BehaviorTree ID="M"><{node_id} {attrs}>{kids}</{node_id}></BehaviorTree></root>'
            factory = bt.BehaviorTreeFactory()
            if bogus:
                with pytest.raises(Exception, match="nonsense_port"):
                    factory.create_tree_from_text(text)
            else:
                factory.create_tree_from_text(text)  # every port we list exists in BT.CPP
        checked += 1
    assert checked >= 35


def test_conversions_msec_counts_thresholds_and_blackboard_refusal():
    timeout = mapping.BUILTINS["Timeout"].port("msec")
    assert mapping.to_field(timeout, "1500") == 1.5 and mapping.to_field(timeout, "2000") == 2
    assert mapping.to_port(timeout, 1.5) == "1500"
    with pytest.raises(mapping.PortValueError, match="blackboard reference"):
        mapping.to_field(timeout, "{t}")
    with pytest.raises(mapping.PortValueError, match="whole number"):
        mapping.to_field(timeout, "1.5s")
    assert mapping.to_field(mapping.BUILTINS["Repeat"].port("num_cycles"), "-1") == -1
    assert mapping.blackboard_key("{=}", "goal") == "goal" and mapping.blackboard_key("lit") is None


# -- built-ins ---------------------------------------------------------------------------

def test_builtins_become_bt_ros_kinds_with_converted_fields_and_tick_like_bt_cpp():
    tree = tree_of("""
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <SetBlackboard value="3" output_key="n"/>
      <SetBlackboard value="{n}" output_key="copy"/>
      <SetBlackboard value="hello" output_key="word"/>
      <Repeat num_cycles="2"><AlwaysSuccess/></Repeat>
      <Timeout msec="1500"><Sleep msec="200"/></Timeout>
      <Delay delay_msec="100"><AlwaysSuccess/></Delay>
      <Parallel success_count="1"><AlwaysSuccess/><AlwaysFailure/></Parallel>
      <ReactiveFallback><AlwaysFailure/><ForceSuccess><AlwaysFailure/></ForceSuccess></ReactiveFallback>
      <RetryUntilSuccessful num_attempts="2"><Inverter><AlwaysFailure/></Inverter></RetryUntilSuccessful>
      <Script code="n := n + 1"/>
      <ScriptCondition code="n == 4 &amp;&amp; word == 'hello'"/>
    </Sequence>
  </BehaviorTree>""")
    main = tree.root
    assert main.name == "main" and main.path == "main"
    assert [c.KIND for c in main.children] == ["set", "set", "set", "repeat", "timeout", "delay", "parallel",
                                               "reactive_fallback", "retry", "script", "check"]
    by_kind = {c.KIND: c for c in main.children}
    assert by_kind["timeout"].seconds == 1.5 and by_kind["delay"].seconds == 0.1
    assert (by_kind["parallel"].success_threshold, by_kind["parallel"].failure_threshold) == (1, 1)
    statuses = run(tree)
    assert statuses[-1] is SUCCESS
    assert tree.blackboard.data == {"n": 4, "copy": 3, "word": "hello"}


def test_alternative_spellings_names_and_sibling_names_like_bt_cpp():
    tree = tree_of("""
  <BehaviorTree ID="Main">
    <Control ID="Fallback" name="try">
      <Condition ID="ScriptCondition" code="false"/>
      <Action ID="AlwaysSuccess" name="a/b"/>
      <SubTree ID="Leaf"/>
      <SubTree ID="Leaf"/>
    </Control>
  </BehaviorTree>
  <BehaviorTree ID="Leaf"><AlwaysSuccess/></BehaviorTree>""")
    assert [c.name for c in tree.root.children] == ["check_0", "a_b", "Leaf", "Leaf_2"]
    assert run(tree)[-1] is SUCCESS


CONDITIONS = """
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="mode := 2; n := 0; n += 5"/>
      <Switch2 variable="{mode}" case_1="1" case_2="2">
        <AlwaysFailure/>
        <Script code="picked := 'two'"/>
        <AlwaysFailure/>
      </Switch2>
      <IfThenElse><ScriptCondition code="n == 5"/><AlwaysSuccess/><AlwaysFailure/></IfThenElse>
      <Precondition if="n > 3" else="FAILURE"><Script code="pre := n * 2"/></Precondition>
      <AlwaysFailure _skipIf="n == 5"/>
      <AlwaysSuccess name="done" _onSuccess="finished := true" _while="n &gt; 0"/>
      <WhileDoElse><ScriptCondition code="n &lt; 0"/><AlwaysFailure/><Script code="other := 'else'"/></WhileDoElse>
      <KeepRunningUntilFailure><Inverter><ScriptCondition code="pre == 10"/></Inverter></KeepRunningUntilFailure>
    </Sequence>
  </BehaviorTree>"""


def _btcpp_run(text: str):
    bt = pytest.importorskip("behaviortreepy")
    tree = bt.BehaviorTreeFactory().create_tree_from_text(text)
    status = tree.tick_while_running()
    return status.name, tree.root_blackboard()


RUN_ONCE = """
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="a := 0; b := 0"/>
      <Repeat num_cycles="3">
        <Fallback>
          <Sequence><RunOnce><AlwaysFailure/></RunOnce><Script code="a += 1"/></Sequence>
          <Script code="b += 1"/>
        </Fallback>
      </Repeat>
      <Repeat num_cycles="2"><RunOnce then_skip="false"><Script code="c := a * 10"/></RunOnce></Repeat>
    </Sequence>
  </BehaviorTree>"""


@pytest.mark.parametrize("body", [CONDITIONS, "REMAP", RUN_ONCE])
def test_imported_trees_end_like_behaviortree_cpp_with_the_same_blackboard(body):
    text = xml(REMAP_BOTH if body == "REMAP" else body)
    status, board = _btcpp_run(text)
    tree = load_string(text, filename="t.xml")
    ours = run(tree)[-1]
    assert ours.name == status
    data = {k: v for k, v in tree.blackboard.data.items() if "__" not in k}  # instance-private keys are not the root's
    if body is RUN_ONCE:  # then_skip="true": the first run, then SKIPPED (not a repeat of the failure)
        assert (data["a"], data["b"], data["c"]) == (2, 1, 20)
    assert sorted(data) == sorted(board.get_keys())
    for key, value in data.items():
        getter = {bool: board.get_bool, int: board.get_int, float: board.get_double}.get(type(value), board.get_string)
        assert getter(key) == value, key


def test_repeated_subtree_uses_are_named_apart_and_bt_cpp_timing_is_asked_for():
    tree = tree_of("""
  <BehaviorTree ID="Main">
    <Sequence>
      <SubTree ID="Work" _autoremap="true"/><SubTree ID="Work" _autoremap="true"/><SubTree ID="Leaf"/>
      <Repeat num_cycles="2"><SequenceWithMemory><AlwaysSuccess/></SequenceWithMemory></Repeat>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Work"><Sequence name="work"><AlwaysSuccess/></Sequence></BehaviorTree>
  <BehaviorTree ID="Leaf"><AlwaysSuccess/></BehaviorTree>""")
    assert [c.name for c in tree.root.children] == ["work", "work_2", "Leaf", "repeat_3"]
    timed = [n for n in tree.nodes if n.KIND in ("repeat", "sequence_with_memory")]
    assert len(timed) == 2 and all(n.btcpp for n in timed)  # BehaviorTree.CPP's timing (see bt_ros/decorators.py)


# -- subtrees and their blackboards --------------------------------------------------------

REMAP = """
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="target := 7"/>
      <SubTree ID="Work" goal="{target}" label="left" result="{out}"/>
      <SubTree ID="Work" name="again" _autoremap="true"/>
      <Script code="@seen := 1"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Work">
    <Sequence>
      <Script code="private := 1"/>
      <Script code="result := goal"/>
      <Script code="tag := label"/>
    </Sequence>
  </BehaviorTree>"""


REMAP_BOTH = REMAP.replace('name="again" _autoremap="true"', 'name="again" _autoremap="true" goal="{target}" label="{word}"'
                           ).replace('<Script code="target := 7"/>', '<Script code="target := 7; word := \'right\'"/>')


def test_subtree_ports_remap_keys_literals_become_private_values_and_autoremap_shares():
    document, problems = xml_document(xml(REMAP), filename="r.xml")
    assert not [p for p in problems if p.severity == "error"]
    assert set(document["subtrees"]) == {"Main", "Work", "Work__2"}
    assert dict(document["blackboard"]) == {"Work_1__label": "left"}
    tree = load_string(xml(REMAP_BOTH), filename="r.xml")
    run(tree)
    data = tree.blackboard.data
    assert data["out"] == 7  # result -> out, goal -> target
    assert data["Work_1__private"] == 1 and data["Work_1__tag"] == "left"  # private to the first instance
    # the second instance: autoremapped keys are the parent's own
    assert data["result"] == 7 and data["private"] == 1 and data["tag"] == "right"
    assert data["seen"] == 1  # @key is the root blackboard's


def test_a_subtree_whose_keys_all_keep_their_names_is_used_as_defined():
    document, _ = xml_document(xml("""
  <BehaviorTree ID="Main"><SubTree ID="Work" x="{x}" _autoremap="true"/></BehaviorTree>
  <BehaviorTree ID="Work"><Script code="x := 1"/></BehaviorTree>"""))
    assert set(document["subtrees"]) == {"Main", "Work"}
    assert document["subtrees"]["Main"]["subtree"]["tree"] == "Work"
    # a tree used only through renamed instances is not also kept as written (its keys are no one's)
    document, problems = xml_document(xml("""
  <BehaviorTree ID="Main"><SubTree ID="Work" x="{y}"/></BehaviorTree>
  <BehaviorTree ID="Work"><Script code="z := x"/></BehaviorTree>"""))
    assert set(document["subtrees"]) == {"Main", "Work__2"} and not problems


def test_include_is_relative_to_the_file_and_yaml_can_include_xml(tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "parts.xml").write_text(xml(
        '<BehaviorTree ID="Part"><Script code="part := true"/></BehaviorTree>', main=None))
    main = tmp_path / "main.xml"
    main.write_text(xml('<include path="lib/parts.xml"/>\n<BehaviorTree ID="Main"><SubTree ID="Part" _autoremap="true"/>'
                        '</BehaviorTree>'))
    tree = load_file(str(main))
    run(tree)
    assert tree.blackboard.data == {"part": True}
    yaml_tree = tmp_path / "use.yaml"
    yaml_tree.write_text("include: [lib/parts.xml]\nroot: {subtree: Part}\n")
    tree = load_file(str(yaml_tree))
    assert run(tree)[-1] is SUCCESS and tree.blackboard.data == {"part": True}
    # the loader's limits hold for XML includes too
    errors = errors_of(main.read_text(), filename=str(main), allowed_dirs=(str(tmp_path / "elsewhere"),))
    assert any("outside the directories trees may be read from" in e for e in errors)


def test_include_cycle_is_refused_where_it_is_written(tmp_path):
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    a.write_text(xml('<include path="b.xml"/>\n<BehaviorTree ID="Main"><AlwaysSuccess/></BehaviorTree>'))
    b.write_text(xml('<include path="a.xml"/>', main=None))
    with pytest.raises(TreeLoadError) as info:
        load_file(str(a))
    assert any("include cycle: a.xml -> b.xml -> a.xml" in str(d) and f"{b}:2:15" in str(d) for d in info.value.errors)


# -- errors, each at its place ---------------------------------------------------------------

def _one_error(body: str, **kwargs) -> tuple[str, str]:
    text = xml(body, **kwargs)
    errors = errors_of(text)
    assert len(errors) == 1, errors
    return text, errors[0]


def test_unknown_node_id_says_did_you_mean_at_its_element():
    text, error = _one_error('<BehaviorTree ID="Main"><Sequence><AlwaysSucess/></Sequence></BehaviorTree>')
    assert error.startswith(f"t.xml:{where(text, '<AlwaysSucess')}: error:")
    assert "unknown node ID 'AlwaysSucess' (did you mean 'AlwaysSuccess'?)" in error and "node library" in error


def test_unknown_and_missing_ports_of_builtins():
    text = xml('<BehaviorTree ID="Main"><Timeout msc="10"><AlwaysSuccess/></Timeout></BehaviorTree>')
    assert errors_of(text) == [
        f"t.xml:{where(text, 'msc=')}: error: Timeout has no port 'msc' (did you mean 'msec'?) (ports: msec)",
        f"t.xml:{where(text, '<Timeout')}: error: Timeout needs port 'msec' (milliseconds)"]
    text, error = _one_error('<BehaviorTree ID="Main"><Repeat><AlwaysSuccess/></Repeat></BehaviorTree>')
    assert f"t.xml:{where(text, '<Repeat')}" in error and "Repeat needs port 'num_cycles'" in error
    text, error = _one_error('<BehaviorTree ID="Main"><Sleep msec="{t}"/></BehaviorTree>')
    assert f"t.xml:{where(text, '{t}')}" in error and "blackboard reference is not supported" in error


def test_a_bad_script_is_reported_at_the_character_inside_the_attribute():
    text, error = _one_error('<BehaviorTree ID="Main"><ScriptCondition code="count == = 0"/></BehaviorTree>')
    assert f"t.xml:{where(text, '= 0')}" in error and "ScriptCondition:" in error
    # entities count as one character of the script; a line break inside the value moves the line
    text, error = _one_error('<BehaviorTree ID="Main"><ScriptCondition code="a &amp;&amp; == 1"/></BehaviorTree>')
    assert f"t.xml:{where(text, '== 1')}" in error
    text, error = _one_error('<BehaviorTree ID="Main"><Script code="a := 1;\n   b := == 2"/></BehaviorTree>')
    assert f"t.xml:{where(text, '== 2')}" in error


def test_missing_subtree_and_remapping_to_nothing():
    text, error = _one_error('<BehaviorTree ID="Main"><SubTree ID="Wrok"/></BehaviorTree>'
                             '<BehaviorTree ID="Work"><AlwaysSuccess/></BehaviorTree>')
    assert f"t.xml:{where(text, 'Wrok', -1)}" in error
    assert "unknown subtree 'Wrok' (did you mean 'Work'?)" in error
    text, error = _one_error('<BehaviorTree ID="Main"><SubTree ID="Work" goal="{}"/></BehaviorTree>'
                             '<BehaviorTree ID="Work"><AlwaysSuccess/></BehaviorTree>')
    assert f"t.xml:{where(text, '{}', -1)}" in error and "remapped to nothing" in error
    text, error = _one_error('<BehaviorTree ID="Main"><SubTree ID="Main"/></BehaviorTree>')
    assert "subtree cycle: Main -> Main" in error


def test_several_trees_need_main_tree_to_execute_and_it_must_exist():
    text, error = _one_error('<BehaviorTree ID="A"><AlwaysSuccess/></BehaviorTree>'
                             '<BehaviorTree ID="B"><AlwaysSuccess/></BehaviorTree>', main=None)
    assert error.startswith("t.xml:1:1: error:") and "2 BehaviorTrees (A, B) and no main_tree_to_execute" in error
    text, error = _one_error('<BehaviorTree ID="Main"><AlwaysSuccess/></BehaviorTree>', main="Mian")
    assert f"t.xml:{where(text, 'Mian', -1)}" in error and "did you mean 'Main'?" in error


def test_only_format_4_and_only_plain_safe_xml():
    _, error = _one_error('<BehaviorTree ID="Main"><AlwaysSuccess/></BehaviorTree>', fmt="3")
    assert "only BTCPP_format=\"4\"" in error and "t.xml:1:20" in error
    secret = "TOP-SECRET-CONTENT"
    errors = errors_of(f'<root BTCPP_format="4">\n  <BehaviorTree ID="Main"><{secret}></BehaviorTree>\n</root>')
    assert errors == ["t.xml:2:49: error: malformed XML: mismatched tag"]
    laughs = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;">]>\n'
              '<root BTCPP_format="4"><BehaviorTree ID="Main"><AlwaysSuccess name="&lol2;"/></BehaviorTree></root>')
    errors = errors_of(laughs)
    assert len(errors) == 1 and "DOCTYPE is not allowed" in errors[0] and errors[0].startswith("t.xml:2:")
    external = '<!DOCTYPE root SYSTEM "file:///etc/passwd"><root BTCPP_format="4"/>'
    assert "DOCTYPE is not allowed" in errors_of(external)[0]
    assert "undefined entity" in errors_of('<root BTCPP_format="4">&x;</root>')[0]
    assert "passwd" not in " ".join(errors_of(external)) and secret not in " ".join(errors)


def test_hostile_xml_is_bounded_subtree_copies_and_nesting():
    trees = [f'<BehaviorTree ID="T{i}"><Sequence><SubTree ID="T{i + 1}" x="{{y}}"/><SubTree ID="T{i + 1}" x="{{z}}"/>'
             f'</Sequence></BehaviorTree>' for i in range(12)]
    text = xml("".join(trees) + '<BehaviorTree ID="T12"><Script code="x := 1"/></BehaviorTree>', main="T0")
    started = time.monotonic()
    errors = errors_of(text)
    assert time.monotonic() - started < 3
    assert len(errors) == 1 and "more than 2000 subtree instances" in errors[0]
    deep = xml('<BehaviorTree ID="Main">' + "<Inverter>" * 300 + "<AlwaysSuccess/>" + "</Inverter>" * 300
               + "</BehaviorTree>")
    errors = errors_of(deep)
    column = len('<BehaviorTree ID="Main">') + 198 * len("<Inverter>") + 1  # the 201st element, root counted
    assert errors == [f"t.xml:2:{column}: error: elements nested deeper than 200 levels"]


def test_nodes_bt_ros_lacks_are_refused_at_their_element():
    text, error = _one_error('<BehaviorTree ID="Main"><LoopInt queue="1;2" value="{v}"><AlwaysSuccess/></LoopInt>'
                             '</BehaviorTree>')
    assert f"t.xml:{where(text, '<LoopInt')}" in error and "LoopInt is not supported by bt_ros" in error


# -- TreeNodesModel and node libraries ----------------------------------------------------------

LIBRARY = """nodes:
  Beep:
    topic: beep
    type: std_msgs/msg/String
    ports:
      text: {in: msg.data, type: string}
  Dock:
    service: dock
    type: std_srvs/srv/Trigger
    ports:
      message: {out: response.message}
  Charged:
    kind: condition
    topic: battery
    type: sensor_msgs/msg/BatteryState
    expr: "msg.percentage > {level}"
    ports:
      level: {default: "0.9"}
"""


def test_a_node_library_maps_custom_ids_to_ros_leaves_with_ports(tmp_path):
    lib = tmp_path / "nodes.yaml"
    lib.write_text(LIBRARY)
    text = xml("""<BehaviorTree ID="Main"><Sequence>
      <Beep text="{greeting}"/><Beep name="b2" text="42"/><Dock message="{dock_message}"/><Charged level="0.5"/>
    </Sequence></BehaviorTree>""")
    document, problems = xml_document(text, node_libraries=(str(lib),))
    assert not [p for p in problems if p.severity == "error"], problems
    kids = document["subtrees"]["Main"]["sequence"]["children"]
    assert kids[0] == {"action": {"topic": "beep", "type": "std_msgs/msg/String", "msg": {"data": "${greeting}"},
                                  "name": "Beep"}}
    assert kids[1]["action"]["msg"] == {"data": "42"}  # a string port keeps its text
    assert kids[2]["action"]["store"] == {"dock_message": "response.message"}
    assert kids[3]["condition"]["expr"] == "msg.percentage > 0.5"
    tree = load_string(text, filename="t.xml", limits=LoadLimits(node_libraries=(str(lib),)))
    assert [n.KIND for n in tree.root.children] == ["action", "action", "action", "condition"]
    # without the library the IDs are unknown, each at its element
    errors = errors_of(text)
    assert len(errors) == 4 and all("unknown node ID" in e for e in errors)


def test_a_literal_port_is_sent_as_written_never_read_as_a_template():
    document, problems = xml_document(xml('<BehaviorTree ID="Main"><PublishString topic_name="t" data="${secret}"/>'
                                          '</BehaviorTree>'))
    assert not problems
    assert document["subtrees"]["Main"]["action"]["msg"] == {"data": "$${secret}"}  # bt_ros's escape of ${
    from bt_ros.templates import compile_template

    assert compile_template("$${secret}").render({}) == "${secret}"


def test_custom_node_port_errors_and_tree_nodes_model_checks(tmp_path):
    lib = tmp_path / "nodes.yaml"
    lib.write_text(LIBRARY)
    text = xml("""<BehaviorTree ID="Main"><Sequence>
      <Beep txt="hi"/>
      <Dock message="literal"/>
      <Beep text="x" volume="3"/>
    </Sequence></BehaviorTree>
    <TreeNodesModel><Action ID="Beep"><input_port name="text"/></Action></TreeNodesModel>""")
    errors = errors_of(text, node_libraries=(str(lib),))
    assert f"t.xml:{where(text, 'txt=')}: error: Beep has no port 'txt' (did you mean 'text'?) (ports: text)" in errors
    assert any("Beep needs port 'text'" in e for e in errors)
    assert any(f"t.xml:{where(text, 'literal', -1)}" in e and "needs a blackboard entry" in e for e in errors)
    assert any(f"t.xml:{where(text, 'volume=')}" in e and "has no port 'volume'" in e for e in errors)


def test_library_errors_are_positioned_in_the_library_file(tmp_path):
    lib = tmp_path / "bad.yaml"
    lib.write_text("nodes:\n  Beep:\n    topic: beep\n    typ: std_msgs/msg/String\n"
                   "  Go:\n    kind: actoin\n  Run:\n    service: x\n    type: std_srvs/srv/Trigger\n"
                   "    ports:\n      out1: {out: response.message, in: request}\n")
    errors = errors_of(xml('<BehaviorTree ID="Main"><AlwaysSuccess/></BehaviorTree>'), node_libraries=(str(lib),))
    assert any(e.startswith(f"{lib}:4:5:") and "has no field 'typ' (did you mean 'type'?)" in e for e in errors)
    assert any(e.startswith(f"{lib}:6:11:") and "unknown leaf kind 'actoin' (did you mean 'action'?)" in e for e in errors)
    assert any(e.startswith(f"{lib}:11:14:") and "'in' or 'out', not both" in e for e in errors)


def test_a_node_whose_library_entry_is_broken_points_at_the_library(tmp_path):
    # The entry's own errors come first; the tree's use says where the node was meant to come
    # from, instead of "unknown node ID ... neither a built-in nor in a node library".
    lib = tmp_path / "bad.yaml"
    lib.write_text("nodes:\n  Beep:\n    topic: beep\n    typ: std_msgs/msg/String\n")
    text = xml('<BehaviorTree ID="Main"><Beep/></BehaviorTree>')
    errors = errors_of(text, node_libraries=(str(lib),))
    assert errors[0].startswith(f"{lib}:4:5:") and "has no field 'typ'" in errors[0]
    assert errors[1:] == [f"t.xml:{where(text, '<Beep')}: error: node 'Beep' comes from the node library {lib}, "
                          "whose entry for it has errors (reported there): fix the library"]


def test_bundled_libraries_have_the_library_shape():
    registry = default_registry()
    problems: list = []
    for name in ("ros_std.yaml", "nav2_example.yaml"):
        with open(os.path.join(BUNDLED_DIR, name), encoding="utf-8") as f:
            nodes = parse_library(f.read(), name, lambda *p: problems.append(p), registry)
        assert not problems, problems
        assert len(nodes) >= 8
    # ros_std's nodes build into trees (the message types are installed; nav2_msgs is not on PyPI)
    tree = tree_of("""<BehaviorTree ID="Main"><Sequence>
      <TriggerService service_name="dock" message="{m}"/><SetBoolService service_name="s" data="true"/>
      <PublishString topic_name="chatter" data="{text}"/><IsBatteryAbove min_level="0.3"/>
      <WaitForBoolTopic topic_name="flag" value="false"/></Sequence></BehaviorTree>""")
    kinds = [(n.KIND, n.name) for n in tree.root.children]
    assert kinds == [("action", "TriggerService"), ("action", "SetBoolService"), ("action", "PublishString"),
                     ("condition", "IsBatteryAbove"), ("wait_for", "WaitForBoolTopic")]


def test_a_nav2_style_tree_with_the_example_library_fails_only_for_want_of_nav2_msgs():
    text = xml("""<BehaviorTree ID="Main"><Sequence>
      <ComputePathToPose goal="{goal}" path="{path}" planner_id="GridBased"/>
      <FollowPath path="{path}"/><Spin spin_dist="1.57"/><ClearEntireCostmap/></Sequence></BehaviorTree>""")
    errors = errors_of(text, node_libraries=(os.path.join(BUNDLED_DIR, "nav2_example.yaml"),))
    assert len(errors) == 4 and all("no ROS interface package 'nav2_msgs'" in e for e in errors), errors
    document, _ = xml_document(text, node_libraries=(os.path.join(BUNDLED_DIR, "nav2_example.yaml"),))
    plan = document["subtrees"]["Main"]["sequence"]["children"][0]["action"]
    assert plan["ros_action"] == "compute_path_to_pose" and plan["store"] == {"path": "result.path"}
    assert plan["goal"] == {"goal": "${goal}", "use_start": False, "planner_id": "GridBased"}  # start: optional


def test_cli_validate_and_show_take_library_options(tmp_path):
    from bt_ros.cli import main

    lib = tmp_path / "nodes.yaml"
    lib.write_text(LIBRARY)
    path = tmp_path / "t.xml"
    path.write_text(xml('<BehaviorTree ID="Main"><Dock message="{m}"/></BehaviorTree>'))
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(["validate", "--library", str(lib), str(path)]) == 0
        assert main(["validate", str(path)]) == 1
        assert main(["show", "--library", str(lib), str(path)]) == 0
    text = out.getvalue()
    assert f"{path}: OK, 1 node (uses ROS leaves)" in text and "unknown node ID 'Dock'" in text
    assert "action Dock (call dock)" in text


# -- the executor: hot reload path and the example against the simulated robot -----------------

def test_the_executors_load_path_accepts_xml_and_its_node_libraries(tmp_path):
    from bt_ros.ros.tree_slot import load

    lib = tmp_path / "nodes.yaml"
    lib.write_text(LIBRARY)
    path = tmp_path / "t.xml"
    path.write_text(xml('<BehaviorTree ID="Main"><Dock message="{m}"/></BehaviorTree>'))
    assert load(str(path), [str(tmp_path)], 5.0, (str(lib),)).tree is not None
    refused = load(str(path), [str(tmp_path)], 5.0)
    assert refused.tree is None and "unknown node ID 'Dock'" in refused.errors[0]
    outside = load(str(path), [str(tmp_path / "trees")], 5.0, (str(lib),))
    assert outside.tree is None


def test_example_pick_place_xml_runs_in_bt_executor_against_the_simulated_robot(tmp_path):
    with SimInThread(motion_time=0.2, gripper_time=0.01) as sim:
        ex = ExecutorProcess(str(tmp_path), EXAMPLE, "-p", "on_finish:=stop")
        try:
            deadline = time.monotonic() + 25
            while time.monotonic() < deadline and "tree finished" not in ex.output():
                time.sleep(0.1)
        finally:
            code = ex.stop()
        log = ex.output()
        events = [what for _, what in sim.events]
    assert "tree finished: SUCCESS" in log, log
    assert code == 0
    started = [e.split(" started")[0] for e in events if " started" in e]
    assert started == ["move_to_object", "move_home"]
    assert "object grasped" in events and "object released" in events


def test_example_fails_after_three_grasp_attempts_with_the_remapped_counter():
    # A YAML tree that includes the XML file and runs its main tree: the same document.
    text = f"include: [{EXAMPLE}]\nroot: {{subtree: PickAndPlace}}\n"
    with SimInThread(motion_time=0.05, gripper_time=0.01, pregrasp_miss_every=1) as sim, \
            RosHarness(text, tick_rate_hz=50.0) as h:
        h.spin_until(lambda: h.bt.state.runs >= 1, timeout=20)
        events = [what for _, what in sim.events]
        assert h.tree.root.status is FAILURE
        assert h.tree.blackboard.data["grasp_tries"] == 3  # Grasp's "tries", remapped to the parent
        assert "Grasp_1__tries" not in h.tree.blackboard.data
        assert not any(e == "object grasped" for e in events)
        assert h.tree.failure() == ("pick_and_place/grasp_retry", "all 3 attempts failed")
