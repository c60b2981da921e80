"""Export to BehaviorTree.CPP v4 XML (bt_ros.btcpp.export) and ``bt_ros convert``.

Round trips are compared by what the trees do: the same node paths, kinds and details,
and, for trees that need no ROS, the same statuses tick by tick on a ManualClock; the
generated trees (test/btcpp_diff.py) by root status, leaves ticked and halted, and
blackboard, step by step. The exported XML of built-in-only trees is also run in
BehaviorTree.CPP (behaviortreepy), with bt_ros's status_queue leaves registered there
as scripted nodes, and compared with bt_ros; the uids of ``tree_xml(uids=True)`` are
checked against the uids BT.CPP itself gives the same nodes.
"""
from __future__ import annotations

import glob
import json
import os
import re
import xml.etree.ElementTree as ET

import btcpp_diff as d
import pytest

from bt_ros import ManualClock, TreeLoadError, load_file, load_string
from bt_ros.btcpp.export import ExportError, convert, tree_xml

HERE = os.path.dirname(os.path.abspath(__file__))
TREES = os.path.join(os.path.dirname(HERE), "trees")
EXAMPLES = sorted(p for p in glob.glob(os.path.join(TREES, "*.yaml")) + glob.glob(os.path.join(TREES, "examples", "*.yaml"))
                  + glob.glob(os.path.join(TREES, "btcpp", "*.xml")) if not p.endswith("bad.yaml"))
GENERATED = 20


#: Kinds whose details show expressions, which the export may write as BT.CPP script
#: (the same expression back, with other parentheses): compared by behaviour instead.
SCRIPTED = {"check", "script", "precondition", "pre_post"}


def _shape(tree):
    return [(n.path, n.KIND, "" if n.KIND in SCRIPTED else repr(n.details())) for n in tree.nodes]


def _statuses(tree, ticks=40):
    clock = ManualClock()
    tree.bind(clock=clock)
    out = []
    for _ in range(ticks):
        tree.tick()
        out.append(sorted((path, s.name) for path, s in tree.statuses().items()))
        clock.advance(0.1)
    return out


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


# -- the example trees ----------------------------------------------------------------------
@pytest.mark.parametrize("source", EXAMPLES, ids=lambda p: os.path.relpath(p, TREES))
def test_every_example_tree_converts_and_loads_back_the_same(source, tmp_path):
    original = load_file(source)
    there = _write(tmp_path, "there.yaml" if source.endswith(".xml") else "there.xml", convert(source))
    back_text = convert(there)
    back = _write(tmp_path, "back.xml" if source.endswith(".xml") else "back.yaml", back_text)
    for path in (there, back):
        again = load_file(path)
        assert _shape(again) == _shape(original), path
        if not original.needs_ros():
            assert _statuses(load_file(path)) == _statuses(load_file(source))


def test_subtrees_stay_subtrees_and_built_ins_are_built_ins():
    text = tree_xml(os.path.join(TREES, "examples", "mission.yaml"))
    root = ET.fromstring(text)
    assert root.attrib == {"BTCPP_format": "4", "main_tree_to_execute": "MainTree"}
    trees = [t.attrib["ID"] for t in root.findall("BehaviorTree")]
    assert trees == ["MainTree", "pick"]
    use = root.find(".//SubTree")
    assert use.attrib == {"ID": "pick", "name": "pick", "_autoremap": "true"}
    assert [e.tag for e in root.find("BehaviorTree[@ID='pick']/Sequence")] == [
        "BtRosLog", "Sleep", "BtRosRetry", "Sleep", "BtRosSet"]
    assert root.find(".//Sleep[@name='move_to_object']").attrib["msec"] == "300"
    # every node that is not a built-in is declared, with its ports
    declared = {m.attrib["ID"]: m for m in root.find("TreeNodesModel")}
    used = {e.tag for e in root.iter() if e.tag.startswith("BtRos")}
    assert used == set(declared)
    assert declared["BtRosStatusQueue"].tag == "Action" and declared["BtRosRetry"].tag == "Decorator"
    assert root.find(".//ScriptCondition").attrib == {"name": "battery_ok", "code": "battery > 0.2"}
    assert [p.attrib["name"] for p in declared["BtRosStatusQueue"].findall("input_port")] == ["queue", "eventually"]
    assert json.loads(root.find("BehaviorTree").attrib["_bt_ros_blackboard"]) == {"battery": 0.9, "picked": 0}


def test_btcpp_timing_is_a_built_in_and_bt_ros_timing_is_not():
    def exported(btcpp):
        return tree_xml({"root": {"repeat": {"count": 2, "btcpp": btcpp, "child": {"always_success": {}}}}})

    assert '<Repeat name="repeat" num_cycles="2">' in exported(True)
    assert '<BtRosRepeat name="repeat" count="2"' in exported(False)
    parallel = tree_xml({"root": {"parallel": {"success_threshold": 1, "children": [
        {"wait": 0.25}, {"wait": 0.0005}, {"always_failure": {}}]}}})
    assert '<Parallel name="parallel" success_count="1" failure_count="3">' in parallel  # bt_ros's default N-M+1, written out
    assert '<Sleep msec="250"/>' in parallel and '<BtRosWait seconds="0.0005"/>' in parallel  # no whole ms


def test_expressions_become_btcpp_script_where_the_languages_agree(tmp_path):
    text = tree_xml({"blackboard": {"a": 0, "b": "x"}, "root": {"sequence": [
        {"pre_post": {"skip_if": "a > 5", "on_success": [{"a": "a + 1"}], "child": {"check": "a - 1 - 1 < 3 and not b == 'y'"}}},
        {"script": {"steps": [{"a": "a * 2"}, {"b": "'done'"}]}},
        {"precondition": {"if": "a >= 0", "else": "SUCCESS", "btcpp": True, "child": {"always_success": {}}}},
        {"check": {"name": "calls", "expr": "len(b) > 0"}},  # no BT.CPP form: a BtRos node
        {"switch": {"variable": "b", "cases": ["x", "y"], "children": [{"always_success": {}}] * 3}},
    ]}})
    root = ET.fromstring(text)
    seq = root.find("BehaviorTree/Sequence")
    assert [e.tag for e in seq] == ["ScriptCondition", "Script", "Precondition", "BtRosCheck", "Switch2"]
    assert seq[0].attrib == {"code": "(((a - 1) - 1) < 3) && (!(b == 'y'))", "_skipIf": "a > 5", "_onSuccess": "a := a + 1"}
    assert seq[1].attrib == {"code": "a := a * 2; b := 'done'"}
    assert seq[2].attrib == {"if": "a >= 0", "else": "SUCCESS"}
    assert seq[4].attrib == {"variable": "{b}", "case_1": "x", "case_2": "y"}
    assert [m.attrib["ID"] for m in root.find("TreeNodesModel")] == ["BtRosCheck"]
    sets = ET.fromstring(tree_xml({"blackboard": {"o": 1}, "root": {"sequence": [
        {"set": {"values": {"a": 5}}}, {"set": {"values": {"b": "'abc'"}}}, {"set": {"values": {"c": "o"}}},
        {"set": {"values": {"d": "true"}}}, {"set": {"values": {"e": "o + 1", "f": 2}}}]}}))
    assert [(e.tag, e.attrib.get("value")) for e in sets.find("BehaviorTree/Sequence")] == [
        ("SetBlackboard", "5"), ("SetBlackboard", "abc"), ("SetBlackboard", "{o}"), ("BtRosSet", None), ("BtRosSet", None)]
    # BT.CPP's '=' (the key must exist) and RunOnce, in the forms the import gives them, go back
    source = '''<root BTCPP_format="4"><BehaviorTree ID="M"><Sequence><Script code="a := 1; a = a + 1"/>
        <RunOnce name="once"><AlwaysSuccess name="init"/></RunOnce></Sequence></BehaviorTree></root>'''
    again = ET.fromstring(tree_xml(_write(tmp_path, "t.xml", source)))
    assert again.find(".//Script").attrib["code"] == "a := 1; a = a + 1"
    assert again.find(".//RunOnce").attrib == {"name": "once"} and again.find(".//RunOnce/AlwaysSuccess") is not None
    assert "_bt_ros_blackboard" not in again.find("BehaviorTree").attrib  # RunOnce's own flag is not written


def test_a_state_machine_is_one_node_that_loads_back(tmp_path):
    source = os.path.join(TREES, "battery_fsm.yaml")
    root = ET.fromstring(tree_xml(source))
    machine = root.find(".//BtRosStateMachine")
    assert set(machine.attrib) == {"name", "yaml"} and json.loads(machine.attrib["yaml"])["initial"]
    assert root.find("TreeNodesModel/Action[@ID='BtRosStateMachine']/input_port").attrib["name"] == "yaml"


def test_leaves_from_a_node_library_go_back_to_their_node_ids(tmp_path):
    source = os.path.join(TREES, "btcpp", "pick_place.xml")
    again = ET.fromstring(convert(_write(tmp_path, "pick.yaml", convert(source))))
    release = again.find(".//TriggerService[@name='release']")
    assert release.attrib == {"name": "release", "service_name": "gripper/open", "timeout": "30"}
    assert again.find(".//TriggerService[@name='close']").attrib["message"] == "{last_grasp}"
    assert again.find(".//IsBatteryAbove").attrib == {"name": "battery_ok", "topic_name": "battery", "min_level": "0.2"}
    model = again.find("TreeNodesModel/Action[@ID='TriggerService']")
    assert [(p.tag, p.attrib["name"]) for p in model if p.tag.endswith("port")] == [
        ("input_port", "service_name"), ("input_port", "timeout"), ("output_port", "message")]
    # a leaf the library's ports cannot give exactly stays a bt_ros leaf
    text = tree_xml({"root": {"action": {"service": "dock", "type": "std_srvs/srv/Trigger"}}})
    assert "<BtRosAction" in text and "TriggerService" not in text  # TriggerService would add timeout=30


def test_xml_to_yaml_is_a_readable_bt_ros_tree():
    text = convert(os.path.join(TREES, "btcpp", "pick_place.xml"))
    assert text.startswith("# converted from pick_place.xml")
    assert "\nroot:\n  subtree: PickAndPlace\n" in text
    assert "    sequence:\n      name: pick_and_place\n      children:\n" in text
    load_string(text)


# -- generated trees --------------------------------------------------------------------------
def _seeds(count, start=0):
    return [pytest.param(seed, id=f"seed{seed}") for seed in range(start, start + count)]


@pytest.mark.parametrize("seed", _seeds(GENERATED))
def test_generated_yaml_to_xml_to_yaml_behaves_the_same(seed, tmp_path):
    doc = d.random_tree(seed, extra=seed % 2 == 0)
    plan = d.random_plan(seed, doc)
    btcpp = seed % 3 == 0
    yaml_file = _write(tmp_path, "tree.yaml", d.to_yaml(doc, btcpp))
    xml_file = _write(tmp_path, "tree.xml", tree_xml(yaml_file))
    back_file = _write(tmp_path, "back.yaml", convert(xml_file))
    expected = d.run_bt_ros_tree(load_file(yaml_file, limits=d.limits()), doc, plan)
    for path in (xml_file, back_file):
        tree = load_file(path, limits=d.limits())
        assert _shape(tree) == _shape(load_file(yaml_file, limits=d.limits()))
        assert d.run_bt_ros_tree(tree, doc, plan) == expected, path


def _xml_and_library(doc, tmp_path):
    xml = d.to_xml(doc)
    xml_file = _write(tmp_path, "tree.xml", xml)
    library = _write(tmp_path, "queues.yaml", json.dumps(d.library(doc, xml)))
    return xml_file, library


@pytest.mark.parametrize("seed", _seeds(12, 1000))
def test_generated_xml_to_yaml_to_xml_behaves_the_same(seed, tmp_path):
    doc = d.random_tree(seed, extra=True)
    plan = d.random_plan(seed, doc)
    xml_file, library = _xml_and_library(doc, tmp_path)
    try:
        original = load_file(xml_file, limits=d.limits(node_libraries=(library,)))
    except TreeLoadError as exc:
        pytest.skip(f"the import refuses it: {exc.errors[0].message}")
    expected = d.run_bt_ros_tree(original, doc, plan)
    yaml_file = _write(tmp_path, "tree.yaml", convert(xml_file, node_libraries=(library,)))
    again = _write(tmp_path, "again.xml", convert(yaml_file))  # no library needed any more
    direct = _write(tmp_path, "direct.xml", tree_xml(xml_file, node_libraries=(library,)))
    for path in (yaml_file, again, direct):  # direct: the leaves are the library's IDs again
        tree = load_file(path, limits=d.limits(node_libraries=(library,) if path == direct else ()))
        assert _shape(tree) == _shape(load_file(xml_file, limits=d.limits(node_libraries=(library,))))
        assert d.run_bt_ros_tree(tree, doc, plan) == expected, path


def _leaf_ids(xml: str) -> dict[str, str] | None:
    """{leaf name: its scripted BT.CPP ID} in a test XML (None when one name has two IDs)."""
    ids: dict[str, str] = {}
    for node_id, name in re.findall(r'<([QC]_[RSF]+)\s+name="([^"]+)"', xml):
        if ids.setdefault(name, node_id) != node_id:
            return None
    return ids


def _for_btcpp(exported: str, ids: dict[str, str] | None) -> str | None:
    """The exported XML with its status_queue leaves as the test's scripted BT.CPP leaves
    (by name: ``Q_...``/``C_...``, which the library maps alike; ports dropped, pre/post
    conditions kept); None if it has other BtRos nodes."""
    if ids is None:
        return None
    root = ET.fromstring(exported)
    for el in root.iter():
        if (el.tag == "BtRosStatusQueue" or re.fullmatch(r"[QC]_[RSF]+", el.tag)) and el.attrib.get("name") in ids:
            el.tag = ids[el.attrib["name"]]
            el.attrib = {k: v for k, v in el.attrib.items() if k == "name" or k.startswith("_")}
        elif el.tag.startswith("BtRos"):
            return None
    for model in root.findall("TreeNodesModel"):
        for entry in list(model):
            if entry.attrib.get("ID") == "BtRosStatusQueue":
                model.remove(entry)
    return ET.tostring(root, encoding="unicode")


def _run_btcpp_uids(xml: str, plan: list[str], doc) -> list[list[int]]:
    """The uids of the scripted leaves BehaviorTree.CPP ticks, step by step."""
    import behaviortreepy as btcpp

    status_of = {"S": btcpp.NodeStatus.SUCCESS, "F": btcpp.NodeStatus.FAILURE, "R": btcpp.NodeStatus.RUNNING}
    factory = btcpp.BehaviorTreeFactory()
    ticked: list[int] = []
    position: dict[int, int] = {}
    for node_id in sorted(set(re.findall(r"<([QC]_[RSF]+)\b", xml))):
        script = node_id[2:]

        def step(node, script=script):
            ticked.append(node.uid())
            i = position.get(node.uid(), 0)
            position[node.uid()] = i + 1
            return status_of[script[min(i, len(script) - 1)]]

        if node_id.startswith("C_"):
            factory.register_simple_condition(node_id, step)
        else:
            factory.register_simple_stateful_action(node_id, step, step, lambda node: None)
    bb = btcpp.Blackboard.create()
    for key, value in doc.blackboard.items():
        bb.set_string(key, value) if isinstance(value, str) else bb.set_int(key, value)
    tree = factory.create_tree_from_text(xml, bb)
    out = []
    for action in plan:
        ticked.clear()
        if action == "halt":
            tree.halt_tree()
        else:
            tree.tick_exactly_once()
        out.append(list(ticked))
    return out


@pytest.mark.parametrize("seed", _seeds(20, 2000))
def test_exported_xml_runs_in_behaviortree_cpp_as_in_bt_ros(seed, tmp_path):
    pytest.importorskip("behaviortreepy")
    doc = d.random_tree(seed, scripts=seed % 2 == 0 or seed % 3 == 0, extra=seed % 3 == 0)  # extra needs scripts:
    # without them the only key is the Switch variable, which BT.CPP reads back as a number here
    plan = d.random_plan(seed, doc)
    xml_file, library = _xml_and_library(doc, tmp_path)
    exported = tree_xml(xml_file, node_libraries=(library,))
    tree = load_file(_write(tmp_path, "exported.xml", exported), limits=d.limits(node_libraries=(library,)))
    ours = d.run_bt_ros_tree(tree, doc, plan)
    runnable = _for_btcpp(exported, _leaf_ids(d.to_xml(doc)))
    assert runnable is not None, "a tree of built-ins exports as built-ins"
    try:
        theirs = d.run_btcpp(doc, plan, xml=runnable)
    except d.BtcppRefused as exc:
        pytest.skip(str(exc))
    if d.first_difference(ours, theirs) is not None:
        pytest.fail("exported XML behaves differently in BT.CPP:\n" + d.explain(doc, plan, ours, theirs))
    # the uids of tree_xml(uids=True) are the ones BT.CPP gives the same nodes
    _, uids = tree_xml(xml_file, uids=True, node_libraries=(library,))
    paths: list[list[str]] = []
    tree = load_file(xml_file, limits=d.limits(node_libraries=(library,)))
    tree.blackboard.update(doc.blackboard)
    tree.bind(clock=ManualClock())
    step: list[str] = []

    def on_tick(node):
        if node.KIND == "status_queue":
            step.append(node.path)

    for action in plan:
        step.clear()
        with tree.traced(on_tick):
            tree.halt() if action == "halt" else tree.tick()
        paths.append(list(step))
    assert [[uids[p] for p in step] for step in paths] == _run_btcpp_uids(runnable, plan, doc)


CORPUS = sorted(glob.glob(os.path.join(HERE, "btcpp_corpus", "*.xml")))


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: os.path.basename(p)[:-4])
def test_the_differential_corpus_exported_behaves_as_behaviortree_cpp_on_the_original(path, tmp_path):
    """Each hand-written corpus tree (every built-in, subtrees, remapping, scripts, pre/post
    conditions), exported again: bt_ros on the export and BT.CPP on the export (where it
    has only built-ins and the scripted leaves) both do what BT.CPP does on the original."""
    pytest.importorskip("behaviortreepy")
    case = d.corpus_case(path)
    xml_file = _write(tmp_path, "case.xml", case.xml)
    library = _write(tmp_path, "queues.yaml", json.dumps(d.library(case.doc, case.xml)))
    try:
        theirs = d.run_btcpp(case.doc, case.plan, xml=case.xml)
    except d.BtcppRefused as exc:
        pytest.skip(str(exc))
    exported = tree_xml(xml_file, node_libraries=(library,))
    back = _write(tmp_path, "exported.xml", exported)
    ours = d.run_bt_ros_tree(load_file(back, limits=d.limits(node_libraries=(library,))), case.doc, case.plan)
    if d.first_difference(ours, theirs) is not None:
        pytest.fail("the exported tree differs from BT.CPP on the original:\n"
                    + d.explain(case.doc, case.plan, ours, theirs))
    through_yaml = _write(tmp_path, "case.yaml", convert(xml_file, node_libraries=(library,)))
    assert d.run_bt_ros_tree(load_file(through_yaml, limits=d.limits()), case.doc, case.plan) == theirs
    runnable = _for_btcpp(exported, _leaf_ids(case.xml))
    assert runnable is not None or "BtRos" in exported
    if runnable is not None and "_bt_ros_blackboard" not in exported:  # BT.CPP gets no initial blackboard
        assert d.run_btcpp(case.doc, case.plan, xml=runnable) == theirs


def test_uids_are_btcpp_s_order_and_name_every_node_path():
    source = os.path.join(TREES, "examples", "mission.yaml")
    text, uids = tree_xml(source, uids=True)
    tree = load_file(source)
    assert set(uids) == set(tree.by_path)
    assert sorted(uids.values()) == [v for v in range(1, 12) if v != 4]  # 4: the <SubTree> element
    root = ET.fromstring(text)
    assert [(t.attrib["ID"], t.attrib["_fullpath"]) for t in root.findall("BehaviorTree")] == [
        ("MainTree", ""), ("pick", "mission/repeat_1/pick")]
    assert root.find(".//SubTree").attrib["_uid"] == "4"
    assert tree_xml(tree, uids=True) == (text, uids)  # a loaded Tree: its source file
    tree.source = "<string>"  # no file: the running nodes, subtrees inlined
    inline, inline_uids = tree_xml(tree, uids=True)
    assert set(inline_uids) == set(tree.by_path) and sorted(inline_uids.values()) == list(range(1, 11))


# -- errors ------------------------------------------------------------------------------------
def test_errors_are_positioned(tmp_path):
    with pytest.raises(ExportError) as info:
        tree_xml(os.path.join(TREES, "examples", "bad.yaml"))
    assert all(e.line > 0 for e in info.value.diagnostics) and len(info.value.diagnostics) > 3
    bad = _write(tmp_path, "bad.xml", '<root BTCPP_format="4">\n<BehaviorTree ID="M">\n'
                                      '  <BtRosStatusQueue queue="[RUNNING" eventualy="SUCCESS"/>\n'
                                      '</BehaviorTree></root>\n')
    with pytest.raises(TreeLoadError) as loaded:
        load_file(bad)
    messages = [(e.line, e.message) for e in loaded.value.errors]
    assert any(line == 3 and "port 'queue': expected JSON" in m for line, m in messages), messages
    assert any(line == 3 and "no port 'eventualy'" in m and "eventually" in m for line, m in messages), messages
    deep = _write(tmp_path, "deep.xml", '<root BTCPP_format="4"><BehaviorTree ID="M">'
                                       f'<BtRosSet values="{"[" * 5000}"/></BehaviorTree></root>')
    with pytest.raises(TreeLoadError, match="nested deeper than 100"):
        load_file(deep)


class _Done:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def test_hostile_btros_elements_are_refused_with_positions_never_a_crash(tmp_path):
    """BtRos* elements are untrusted input like any XML: every kind, with values that are
    not JSON, JSON of the wrong shape, huge, deep, or unknown ports, loads or is refused
    with positioned errors (TreeLoadError), and nothing else escapes."""
    import random
    from xml.sax.saxutils import quoteattr

    from bt_ros.btcpp.native import native_id
    from bt_ros.registry import default_registry

    registry = default_registry()
    values = ["[", "{", "}", "null", "1e999", "9" * 5000, "[" * 99 + "]" * 99, '{"a":' * 150, "true", "-1",
              '["RUNNING"]', '{"x": "y"}', "", "\u0000", "&lt;x/&gt;", "${", "{key}", "[1,2,3]"]
    rng = random.Random(7)
    good = json.dumps({"x": 1})
    refused = 0
    for i in range(80):
        kind = rng.choice(registry.kinds())
        spec = registry.get(kind)
        ports = [f.name for f in spec.fields] + ["yaml", "bogus"]
        attrs = " ".join(f"{port}={quoteattr(rng.choice(values))}" for port in rng.sample(ports, rng.randint(0, min(3, len(ports)))))
        inner = "<AlwaysSuccess/>" * (spec.category.value != "leaf" and spec.parse is None) * rng.randint(0, 2)
        text = (f'<root BTCPP_format="4"><BehaviorTree ID="M" _bt_ros_blackboard={quoteattr(rng.choice(values) if i % 5 == 0 else good)}>'
                f"<{native_id(kind)} {attrs}>{inner}</{native_id(kind)}></BehaviorTree></root>")
        path = _write(tmp_path, f"h{i}.xml", text)
        try:
            load_file(path)
        except TreeLoadError as exc:
            refused += 1
            assert all(e.line >= 1 and e.column >= 1 for e in exc.errors)
            assert not [e for e in exc.errors if "could not load the tree" in e.message], exc  # no internal error
    assert 20 < refused < 80


def _cli(capsys, *args):
    from bt_ros.cli import main

    capsys.readouterr()
    code = main(["convert", *args])
    out, err = capsys.readouterr()
    return _Done(code, out, err)


def test_convert_command(tmp_path, capsys):
    source = os.path.join(TREES, "examples", "mission.yaml")
    out = tmp_path / "mission.xml"
    done = _cli(capsys, source, "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert out.read_text().startswith('<?xml version="1.0"') and "wrote" in done.stderr
    to_stdout = _cli(capsys, str(out), "-o", "-")
    assert to_stdout.returncode == 0 and "root:\n  subtree: MainTree" in to_stdout.stdout
    link = tmp_path / "same.xml"
    link.symlink_to(source)
    refused = _cli(capsys, source, "-o", str(link))
    assert refused.returncode == 2 and "refusing to overwrite the input" in refused.stderr
    assert open(source).read().startswith("# A pick-and-place")
    wrong = _cli(capsys, source, "-o", str(tmp_path / "x.yaml"))
    assert wrong.returncode == 2 and "writes XML" in wrong.stderr
    bad = _cli(capsys, os.path.join(TREES, "examples", "bad.yaml"), "-o", str(tmp_path / "bad.xml"))
    assert bad.returncode == 1 and re.search(r"bad\.yaml:\d+:\d+: error", bad.stderr)
    assert not (tmp_path / "bad.xml").exists()


def test_convert_prints_the_warnings_validate_would(tmp_path, capsys):
    source = tmp_path / "stray.xml"
    source.write_text('<root BTCPP_format="4">stray text<BehaviorTree ID="T"><AlwaysSuccess/></BehaviorTree></root>\n')
    done = _cli(capsys, str(source), "-o", str(tmp_path / "stray.yaml"))
    assert done.returncode == 0, done.stderr
    assert "warning: text directly inside <root> is ignored" in done.stderr, done.stderr
