"""bt_ros against BehaviorTree.CPP 4.8 (behaviortreepy), tick by tick.

Every case runs a plan of ticks (and halts of the whole tree) on both engines and
compares, per step: the root status, the scripted leaves ticked in order, the scripted
leaves halted in order, and the blackboard keys the scripts write. Nothing is
normalized except what bt_ros documents as its choice: statuses of finished nodes are
not compared (BT.CPP resets them to IDLE), and bt_ros's own timing of repeat, retry and
sequence_with_memory differs from BT.CPP's unless their ``btcpp: true`` option is set
(the XML importer sets it); see test/btcpp_diff.py for the generator and runners.

Two ways into bt_ros:
* YAML: the generator (or the corpus parser) writes the same tree as a bt_ros document;
* XML: bt_ros loads the very XML BT.CPP gets, through bt_ros.btcpp's importer, with a
  node library that maps the scripted leaf IDs (``Q_RRS``) to ``status_queue`` leaves.
"""
from __future__ import annotations

import glob
import json
import os

import btcpp_diff as d
import pytest

from engine_helpers import Harness, control, decorator, queue

pytest.importorskip("behaviortreepy")

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = sorted(glob.glob(os.path.join(HERE, "btcpp_corpus", "*.xml")))
#: Kinds whose default bt_ros timing differs from BT.CPP's (documented; option btcpp).
TIMING_KINDS = {"Repeat", "RetryUntilSuccessful", "SequenceWithMemory", "Precondition"}
GENERATED = 600
GENERATED_DEFAULT = 400
GENERATED_XML = 250


def _btcpp(doc: d.Doc, plan: list[str], xml: str | None = None) -> list[d.Step]:
    try:
        return d.run_btcpp(doc, plan, xml=xml)
    except d.BtcppRefused as exc:  # nothing to compare with: say so, do not pass
        pytest.skip(str(exc))


def _agree(doc: d.Doc, plan: list[str], ours: list[d.Step], theirs: list[d.Step]) -> None:
    if d.first_difference(ours, theirs) is not None:
        pytest.fail("bt_ros and BehaviorTree.CPP differ:\n" + d.explain(doc, plan, ours, theirs))


# ---------------------------------------------------------------------------------
# Generated trees, through YAML
# ---------------------------------------------------------------------------------

def _seeds(count: int, start: int = 0):
    return [pytest.param(seed, id=f"seed{seed}") for seed in range(start, start + count)]


def test_the_generator_covers_every_built_in_it_claims():
    kinds = set()
    plans_with_halts = 0
    conditions = set()
    for seed in range(GENERATED):
        doc = d.random_tree(seed, extra=True)
        kinds |= {n.kind for n in doc.nodes()}
        conditions |= {c for n in doc.nodes() for c in n.conds}
        plans_with_halts += "halt" in d.random_plan(seed, doc)
    assert set(d.CONTROLS) | set(d.DECORATORS) <= kinds
    assert {"Q", "Script", "ScriptCondition", "SubTree", "AlwaysSuccess", "AlwaysFailure", "IfThenElse",
            "WhileDoElse", "Switch2", "Switch3", "Precondition"} <= kinds
    assert conditions == set(d.CONDITIONS) | set(d.POST_SCRIPTS)
    assert plans_with_halts > GENERATED // 6
    remapped = [n for seed in range(GENERATED) for n in d.random_tree(seed, extra=True).nodes()
                if n.kind == "SubTree" and "remap" in n.attrs]
    assert len(remapped) > GENERATED // 20


@pytest.mark.parametrize("seed", _seeds(GENERATED))
def test_generated_tree_with_btcpp_timing_matches_behaviortree_cpp(seed):
    doc = d.random_tree(seed, extra=True)
    plan = d.random_plan(seed, doc)
    _agree(doc, plan, d.run_bt_ros_yaml(doc, plan, btcpp=True), _btcpp(doc, plan))


@pytest.mark.parametrize("seed", _seeds(GENERATED_DEFAULT, start=10_000))
def test_generated_tree_without_the_timing_kinds_matches_behaviortree_cpp_in_bt_ros_default_timing(seed):
    doc = d.random_tree(seed, extra=True)
    if TIMING_KINDS & {n.kind for n in doc.nodes()}:
        doc = _without_timing_kinds(doc)
    plan = d.random_plan(seed, doc)
    _agree(doc, plan, d.run_bt_ros_yaml(doc, plan, btcpp=False), _btcpp(doc, plan))


def _without_timing_kinds(doc: d.Doc) -> d.Doc:
    """The same tree with repeat/retry replaced by ForceSuccess/Inverter, SequenceWithMemory
    by Sequence and Precondition by Inverter."""
    def strip(node: d.N) -> d.N:
        kind, attrs = node.kind, node.attrs
        if kind in ("Repeat", "RetryUntilSuccessful", "Precondition"):
            kind, attrs = "ForceSuccess" if kind == "Repeat" else "Inverter", {}
        elif kind == "SequenceWithMemory":
            kind = "Sequence"
        return d.N(kind, node.name, [strip(c) for c in node.children], dict(attrs), dict(node.conds))

    return d.Doc(strip(doc.root), {k: strip(v) for k, v in doc.subtrees.items()}, dict(doc.blackboard),
                 list(doc.watch))


# ---------------------------------------------------------------------------------
# The hand-written corpus
# ---------------------------------------------------------------------------------

def _corpus_ids():
    return [pytest.param(path, id=os.path.basename(path)[:-4]) for path in CORPUS]


def test_the_corpus_covers_every_built_in_scripts_subtrees_and_conditions():
    text = "".join(open(path, encoding="utf-8").read() for path in CORPUS)
    for tag in (*d.CONTROLS, *d.DECORATORS, "AlwaysSuccess", "AlwaysFailure", "Sleep", "Delay", "Script",
                "ScriptCondition", "SubTree", "_autoremap", "_skipIf", "_failureIf", "_successIf",
                "_while", "_onSuccess", "_onFailure", "_post", "plan: ", "IfThenElse", "WhileDoElse",
                "<Switch", "<Precondition", "<C_", 'then_skip="false"', "<RunOnce name=\"init_once\">"):
        assert tag in text, tag
    assert len(CORPUS) >= 15


@pytest.mark.parametrize("path", _corpus_ids())
def test_corpus_tree_through_yaml_matches_behaviortree_cpp(path):
    case = d.corpus_case(path)
    if case.unsupported:
        pytest.skip(f"no YAML form here ({case.unsupported}); compared through the XML import")
    theirs = _btcpp(case.doc, case.plan, xml=case.xml)
    _agree(case.doc, case.plan, d.run_bt_ros_yaml(case.doc, case.plan, btcpp=True), theirs)
    kinds = {n.kind for n in case.doc.nodes()}
    if not TIMING_KINDS & kinds:  # bt_ros's default timing is BT.CPP's for every other kind
        _agree(case.doc, case.plan, d.run_bt_ros_yaml(case.doc, case.plan, btcpp=False), theirs)


# ---------------------------------------------------------------------------------
# Through the XML importer: the very XML BehaviorTree.CPP gets
# ---------------------------------------------------------------------------------

def _load_xml(xml: str, doc: d.Doc, tmp_path):
    pytest.importorskip("bt_ros.btcpp.importer", reason="needs bt_ros.btcpp.importer (h1-import)")
    from bt_ros import TreeLoadError, load_file

    tree_file = tmp_path / "tree.xml"
    tree_file.write_text(xml, encoding="utf-8")
    library = tmp_path / "queues.yaml"
    library.write_text(json.dumps(d.library(doc, xml)), encoding="utf-8")
    try:
        return load_file(str(tree_file), limits=d.limits(node_libraries=(str(library),)))
    except TreeLoadError as exc:
        missing = [e.message for e in exc.errors if "not yet supported" in e.message]
        if missing and len(missing) == len(exc.errors):  # refused, and saying so: not wrong
            pytest.skip(f"the XML import refuses it for now: {missing[0]}")
        raise


def test_the_xml_importer_gives_every_kind_with_a_btcpp_option_behaviortree_cpp_timing(tmp_path):
    xml = ('<root BTCPP_format="4"><BehaviorTree ID="M"><SequenceWithMemory><Repeat num_cycles="2">'
           '<RetryUntilSuccessful num_attempts="2"><Precondition if="true" else="FAILURE"><AlwaysSuccess/>'
           '</Precondition></RetryUntilSuccessful></Repeat></SequenceWithMemory></BehaviorTree></root>')
    tree = _load_xml(xml, d.Doc(d.N("AlwaysSuccess", "x")), tmp_path)
    with_option = [n for n in tree.nodes if hasattr(n, "btcpp")]
    assert {n.KIND for n in with_option} >= {"repeat", "retry", "sequence_with_memory", "precondition"}
    assert all(n.btcpp for n in with_option)


def _xml_case(doc: d.Doc, plan: list[str], xml: str, tmp_path) -> None:
    tree = _load_xml(xml, doc, tmp_path)
    theirs = _btcpp(doc, plan, xml=xml)
    _agree(doc, plan, d.run_bt_ros_tree(tree, doc, plan), theirs)


#: Differences found through the XML import and not fixed yet: strict, so a fix shows.
KNOWN_IMPORT_BUGS: dict[str, str] = {
    # "subtree_autoremap" (two uses of one tree whose root has its own name) fixed in the importer:
    # the second use is named apart (root name, then _2), as bt_ros names repeated subtree uses.
}


def _xml_corpus_ids():
    return [
        pytest.param(path, id=name, marks=[pytest.mark.xfail(strict=True, reason=KNOWN_IMPORT_BUGS[name])]
                     if name in KNOWN_IMPORT_BUGS else [])
        for path, name in ((p, os.path.basename(p)[:-4]) for p in CORPUS)
    ]


@pytest.mark.parametrize("path", _xml_corpus_ids())
def test_corpus_tree_through_the_xml_importer_matches_behaviortree_cpp(path, tmp_path):
    case = d.corpus_case(path)
    _xml_case(case.doc, case.plan, case.xml, tmp_path)


@pytest.mark.parametrize("seed", _seeds(GENERATED_XML, start=20_000))
def test_generated_tree_through_the_xml_importer_matches_behaviortree_cpp(seed, tmp_path):
    doc = d.random_tree(seed, extra=True)
    plan = d.random_plan(seed, doc)
    _xml_case(doc, plan, d.to_xml(doc), tmp_path)


# ---------------------------------------------------------------------------------
# The btcpp option, pinned per tick (regression tests of what the differential found)
# ---------------------------------------------------------------------------------

def test_btcpp_repeat_starts_the_next_run_in_the_same_tick_after_a_running_run():
    child = queue("a", "R S R S R S")
    default = Harness(decorator("repeat", "r", child, count=3))
    btcpp = Harness(decorator("repeat", "r", child, count=3, btcpp=True))
    #  tick | default r a  | btcpp r a    (a: R S R S R S)
    #    1  |  R R         |  R R
    #    2  |  R S  next   |  R R         a succeeded after RUNNING: run 2 starts now
    #    3  |  R R         |  R R         run 3 starts now
    #    4  |  R S         |  S S
    assert [default.tick() for _ in range(4)] == ["R R", "R S", "R R", "R S"]
    assert [btcpp.tick() for _ in range(4)] == ["R R", "R R", "R R", "S S"]
    assert btcpp.ticked == ["r", "a"]


def test_btcpp_repeat_still_pauses_after_a_run_that_ended_at_once():
    h = Harness(decorator("repeat", "r", queue("a", "S"), count=3, btcpp=True))
    assert [h.tick() for _ in range(3)] == ["R S", "R S", "S S"]
    assert h.ticked == ["r", "a"]


def test_btcpp_retry_starts_the_next_attempt_in_the_same_tick_after_a_running_attempt():
    h = Harness(decorator("retry", "r", queue("a", "R F R F S"), attempts=3, btcpp=True))
    #  tick | r | a     a: R F R F S
    #    1  | R | R
    #    2  | R | R     F after RUNNING: attempt 2 ticked in the same tick (R)
    #    3  | S | S     F after RUNNING, attempt 3 at once: S
    assert h.tick() == "R R"
    assert h.tick() == "R R"
    assert h.ticked == ["r", "a", "a"]
    assert h.tick() == "S S"
    assert h.ticked == ["r", "a", "a"]
    assert h.tree.root.failed == 2


def test_btcpp_retry_halted_between_runs_starts_counting_again():
    h = Harness(decorator("retry", "r", queue("a", "R F R R R F"), attempts=2, btcpp=True))
    assert h.tick() == "R R"
    assert h.tick() == "R R"  # attempt 2 running
    h.halt()
    assert h.halted == ["a", "r"]
    assert h.tick() == "R R"  # a fresh activation: two attempts again
    assert h.tree.root.failed == 0


def test_btcpp_sequence_with_memory_pauses_after_each_child_that_succeeds_at_once():
    children = (queue("a", "S"), queue("b", "S"), queue("c", "R S"))
    h = Harness(control("sequence_with_memory", "m", *children, btcpp=True))
    #  tick | m | a | b | c
    #    1  | R | S | - | -     a succeeded on its first tick: RUNNING, b next
    #    2  | R | S | S | -
    #    3  | R | S | S | R
    #    4  | S | S | S | S     c succeeded after RUNNING: no pause, and it is the last
    assert h.tick() == "R S - -"
    assert h.ticked == ["m", "a"]
    assert h.tick() == "R S S -"
    assert h.ticked == ["m", "b"]
    assert h.tick() == "R S S R"
    assert h.tick() == "S S S S"
    default = Harness(control("sequence_with_memory", "m", *children))
    assert default.tick() == "R S S R"


def test_btcpp_sequence_with_memory_resumes_after_the_pause_also_when_halted_in_it():
    h = Harness(control("sequence_with_memory", "m", queue("a", "S"), queue("b", "R S"), btcpp=True))
    assert h.tick() == "R S -"
    h.halt()
    assert h.halted == ["m"]
    assert h.tick() == "R S R"
    assert h.ticked == ["m", "b"]  # a is not run again, as in BehaviorTree.CPP


def test_btcpp_sequence_with_memory_after_a_failure_resumes_at_the_failed_child():
    h = Harness(control("sequence_with_memory", "m", queue("a", "S"), queue("b", "F S"),
                        queue("c", "S"), btcpp=True))
    assert h.tick() == "R S - -"
    assert h.tick() == "F S F -"
    assert h.tick() == "R S S -"  # b succeeds at once: pause before c
    assert h.ticked == ["m", "b"]
    assert h.tick() == "S S S S"


def test_parallel_for_all_counts_a_child_skipped_in_this_tick_also_when_a_later_child_succeeds():
    # Found by the generator (seed 103376): BT.CPP 4.8 checks "successes + skipped >=
    # all" after every child, so a later child's success decides too.
    skipped = decorator("pre_post", "pp", queue("a", "S"), skip_if="true")
    h = Harness(control("parallel", "p", skipped, queue("b", "R S")))
    #  tick | p | pp | a | b
    #    1  | R | -  | - | R     pp SKIPPED, b RUNNING
    #    2  | S | -  | - | S     b succeeds: 1 success + 1 skipped = all
    assert h.tick() == "R - - R"
    assert h.tick() == "S - - S"
    assert h.ticked == ["p", "pp", "b"]
    xml = ('<root BTCPP_format="4"><BehaviorTree ID="M"><Parallel success_count="-1" failure_count="1">'
           '<Q_S name="a" _skipIf="true"/><Q_RS name="b"/></Parallel></BehaviorTree></root>')
    doc = d.Doc(d.N("Parallel", "p", [d.N("Q", "a", attrs={"script": "S"}), d.N("Q", "b", attrs={"script": "R S"})]))
    assert [s.status for s in d.run_btcpp(doc, ["tick", "tick"], xml=xml)] == ["RUNNING", "SUCCESS"]
