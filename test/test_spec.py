"""Node kinds as typed specs (bt_ros.spec), and what the loader does with them.

Pins the items of issue 8's "seams": one NodeKind for every source of kinds, guarded
plugin nodes, expression locals per kind, linear state-machine loading, and repeated
subtree uses among siblings. Pure engine tests (no ROS traffic; the ROS kinds are
only loaded, which imports message types and nothing else).
"""
from __future__ import annotations

import gc
import logging
import subprocess
import sys
import textwrap
import time

import pytest

from bt_ros import FAILURE, RUNNING, SUCCESS, Leaf, ManualClock, Node, TreeLoadError, load_string
from bt_ros.fields import NUMBER, Field
from bt_ros.registry import Registry, RegistryError, builtin_kinds, default_registry
from bt_ros.spec import Category, NodeKind, Problem, spec_of
from bt_ros.status import Status

from engine_helpers import install_distribution


def _builtins() -> Registry:
    return Registry(builtin_kinds())


def _warnings(text: str, registry: Registry | None = None) -> list[str]:
    return [d.message for d in load_string(textwrap.dedent(text), registry=registry).warnings]


# -- 1. the spec, and guarded plugin nodes ---------------------------------------------
class Explodes(Node):
    """A plugin node written against Node directly: its tick raises."""

    KIND = "explodes"

    def tick(self) -> Status:
        raise RuntimeError("boom")


class ReturnsNothing(Node):
    """Forgets to return a status."""

    KIND = "returns_nothing"

    def tick(self) -> Status:
        self.status = RUNNING
        return None  # type: ignore[return-value]


class RunsThenExplodes(Node):
    """RUNNING first, then raises: it must still get on_halt to cancel its work."""

    KIND = "runs_then_explodes"
    halted = 0

    def tick(self) -> Status:
        if self.status is RUNNING:
            raise ValueError("lost the server")
        self.status = RUNNING
        return RUNNING

    def on_halt(self) -> None:
        RunsThenExplodes.halted += 1  # type(self) is the guarded subclass


def _plugin_registry() -> Registry:
    registry = _builtins()
    for cls in (Explodes, ReturnsNothing, RunsThenExplodes):
        registry.register(cls)  # not trusted: a plugin
    return registry


def _ticked(text: str, registry: Registry) -> tuple:
    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    logger = logging.getLogger("test_spec.guard")
    logger.addHandler(Keep())
    tree = load_string(text, registry=registry)
    tree.bind(clock=ManualClock(), logger=logger)
    return tree, records


@pytest.mark.parametrize(("kind", "reason"), [
    ("explodes", "raised RuntimeError: boom"),
    ("returns_nothing", "returned None, not RUNNING, SUCCESS or FAILURE"),
])
def test_spec_plugin_node_that_is_not_a_leaf_fails_instead_of_breaking_the_tick(kind, reason):
    tree, records = _ticked(f"root: {{sequence: [{{always_success: {{}}}}, {{{kind}: {{}}}}, {{always_success: {{}}}}]}}",
                            _plugin_registry())
    assert tree.tick() is FAILURE  # Tree.tick() neither raises nor returns None
    node = tree.nodes[2]
    assert node.status is FAILURE and node.reason == reason
    assert tree.failure() == (node.path, reason)
    assert any(reason in r.getMessage() and node.path in r.getMessage() for r in records)
    assert tree.tick() is FAILURE  # and again on the next tick


def test_spec_guarded_plugin_node_is_halted_when_it_fails_while_running():
    RunsThenExplodes.halted = 0
    tree, _ = _ticked("root: {sequence: [{runs_then_explodes: {}}]}", _plugin_registry())
    assert tree.tick() is RUNNING
    assert tree.tick() is FAILURE
    assert RunsThenExplodes.halted == 1 and tree.nodes[1].reason == "raised ValueError: lost the server"
    assert tree.tick() is RUNNING  # a fresh activation works
    tree.halt()  # halting a guarded node still reaches its on_halt
    assert RunsThenExplodes.halted == 2 and tree.nodes[1].status.name == "IDLE"


def test_spec_guard_survives_tracing_and_bt_ros_own_nodes_are_not_wrapped():
    tree, _ = _ticked("root: {sequence: [{always_success: {}}, {explodes: {}}]}", _plugin_registry())
    seen: list[str] = []
    with tree.traced(lambda node: seen.append(node.path)):  # tracing shadows tick per instance
        assert tree.tick() is FAILURE
    assert seen == ["sequence", "sequence/always_success_0", "sequence/explodes_1"]
    assert type(tree.nodes[1]).__module__ == "bt_ros.leaves"  # trusted: its own class
    assert isinstance(tree.nodes[2], Explodes) and type(tree.nodes[2]) is not Explodes


def test_spec_a_nodekind_plugin_is_guarded_and_may_declare_needs_ros():
    def create(name: str, values: dict, children: list) -> Node:
        return Explodes(name)

    registry = _builtins()
    registry.register(NodeKind("remote", Category.LEAF, create=create, needs_ros=True))
    tree, _ = _ticked("root: {remote: {}}", registry)
    assert [n.path for n in tree.needs_ros()] == ["remote"]  # the spec says so
    assert tree.tick() is FAILURE and tree.root.reason == "raised RuntimeError: boom"


def test_spec_of_a_class_carries_fields_aliases_locals_and_typed_problems():
    class Sprinkle(Leaf):
        """Waters the lawn.

        More detail that is not the description."""

        KIND = "sprinkle"
        ALIASES = ("water",)
        LOCALS = frozenset({"pressure"})
        FIELDS = (Field("litres", NUMBER, "How much.", default=2.0, minimum=0),)

        @classmethod
        def check(cls, values, n_children):  # the older convention: str and tuples
            return ["plain message", ("litres", (), "too much")] if values["litres"] > 10 else []

        def __init__(self, name, litres):
            super().__init__(name)
            self.litres = litres

        def on_running(self):
            return SUCCESS

    spec = spec_of(Sprinkle)
    assert (spec.kind, spec.category, spec.aliases, spec.locals) == ("sprinkle", Category.LEAF, ("water",), {"pressure"})
    assert spec.doc == "Waters the lawn." and spec.node_class is Sprinkle and not spec.structured
    assert spec.check({"litres": 11}, 0) == [Problem("plain message"), Problem("too much", "litres")]
    registry = _builtins()
    registry.register(Sprinkle)
    assert load_string("root: {water: {}}", registry=registry).root.litres == 2.0  # the field's default
    with pytest.raises(TreeLoadError) as info:
        load_string("root: {sprinkle: {litres: 11}}", registry=registry)
    assert [(d.column, d.message) for d in info.value.errors] == [(8, "plain message"), (27, "'litres': too much")]


def test_spec_registry_refuses_clashes_and_malformed_specs():
    registry = _builtins()
    with pytest.raises(RegistryError, match="already registered"):
        registry.register(NodeKind("sequence", Category.CONTROL, create=lambda name, values, children: Explodes(name)))
    with pytest.raises(RegistryError, match="needs a create hook"):
        registry.register(NodeKind("nothing", Category.LEAF))
    with pytest.raises(RegistryError, match="KIND must be a new identifier"):
        registry.register(NodeKind("child", Category.LEAF))
    with pytest.raises(RegistryError, match="FIELDS"):
        registry.register(NodeKind("odd", Category.LEAF, fields=(Field("name", NUMBER),)))
    spec = registry.get("check")
    assert spec is not None and registry.register(spec.node_class, trusted=True).kind == "check"  # the same class again


def test_spec_problem_points_inside_a_field_value():
    ok = NodeKind("probe", Category.LEAF, fields=(Field("target", __import__("bt_ros.fields").fields.MAPPING),),
                  check=lambda values, n: [Problem("bad axis", "target", ("pose", "z"))],
                  create=lambda name, values, children: Explodes(name))
    registry = _builtins()
    registry.register(ok)
    with pytest.raises(TreeLoadError) as info:
        load_string("root:\n  probe:\n    target:\n      pose: {x: 1, z: 2}\n", registry=registry)
    (error,) = info.value.errors
    assert (error.line, error.column, error.message) == (4, 20, "'target': bad axis")


# -- 2. every source of kinds goes through the registry ----------------------------------
PLUGIN = '''
from bt_ros import Node, SUCCESS
from bt_ros.spec import Category, NodeKind

class Flaky(Node):
    KIND = "flaky"
    def tick(self):
        raise OSError("sensor unplugged")

def _make(name, values, children):
    return Flaky(name)

FLAKY_SPEC = NodeKind("flaky_spec", Category.LEAF, create=_make, doc="A spec-declared plugin.")
NOT_A_LEAF = NodeKind("wrapper", Category.DECORATOR)
KINDS = (FLAKY_SPEC, NOT_A_LEAF)
'''


@pytest.fixture()
def spec_plugin(tmp_path, monkeypatch):
    install_distribution(tmp_path, "spec-leaves", {"spec_leaves": PLUGIN},
                         {"cls": "spec_leaves:Flaky", "specs": "spec_leaves:KINDS"})
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("spec_leaves", None)


def test_spec_entry_points_may_name_nodekinds_and_classes_and_both_are_guarded(spec_plugin):
    registry = _builtins()
    problems = registry.load_entry_points()
    assert registry.get("flaky") is not None and registry.get("flaky_spec") is not None
    assert registry.get("action") is not None  # bt_ros's own 'ros' entry point, like any plugin
    assert len(problems) == 1 and "'wrapper' is not a leaf" in problems[0]  # reported, skipped
    assert registry.load_entry_points() == problems  # loading twice is no clash
    for kind in ("flaky", "flaky_spec"):
        tree, _ = _ticked(f"root: {{fallback: [{{{kind}: {{}}}}, {{always_failure: {{}}}}]}}", registry)
        assert tree.tick() is FAILURE
        assert tree.nodes[1].reason == "raised OSError: sensor unplugged"


def test_spec_ros_kinds_come_through_the_entry_point_and_the_engine_imports_no_bt_ros_ros():
    code = textwrap.dedent("""
        import sys
        from bt_ros.registry import Registry, builtin_kinds, default_registry
        from bt_ros.loader import load_string
        load_string("root: {check: 'x > 1'}\\nblackboard: {x: 2}", registry=Registry(builtin_kinds()))
        assert not [m for m in sys.modules if m.startswith("bt_ros.ros")], sorted(sys.modules)
        spec = default_registry().get("condition")
        assert spec.needs_ros and spec.locals == {"msg"}, spec
        assert "bt_ros.ros.kinds" in sys.modules and "rclpy" not in sys.modules
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_spec_ros_tree_still_needs_ros():
    tree = load_string("root: {wait_for: {topic: /n, type: std_msgs/msg/Int32, expr: 'msg.data > 1'}}")
    assert [n.path for n in tree.needs_ros()] == ["wait_for"]
    assert tree.root.timeout == 60.0  # the field's default, stated in the schema too
    assert default_registry().get("wait_for").field_named("timeout").json_schema()["default"] == 60.0


# -- 3. expression locals per kind ----------------------------------------------------------
MSG_WARNING = "reads 'msg', which is not on the initial blackboard and no node writes it"


def test_locals_a_check_reading_msg_is_warned_even_beside_a_condition():
    warnings = _warnings("""
        root:
          sequence:
            - condition: {topic: /n, type: std_msgs/msg/Int32, expr: "msg.data > 1"}
            - check: "msg.ok"
    """)
    assert warnings == [MSG_WARNING]


def test_locals_each_kind_may_read_its_own():
    assert _warnings("""
        root:
          sequence:
            - condition: {topic: /n, type: std_msgs/msg/Int32, expr: "msg.data > 1"}
            - wait_for: {topic: /n, type: std_msgs/msg/Int32, expr: "msg.data > 2", store: {seen: msg.data}}
            - action: {service: /trigger, type: std_srvs/srv/Trigger, success: "response.success", store: {said: response.message}}
            - check: "seen > 2 and said != ''"
    """) == []


def test_locals_are_not_the_union_of_every_kinds():
    warnings = _warnings("""
        root:
          sequence:
            - action: {service: /trigger, type: std_srvs/srv/Trigger, success: "response.success"}
            - check: "response.success"
            - set: {values: {copy: "result"}}
    """)
    assert sorted(warnings) == sorted([
        MSG_WARNING.replace("'msg'", "'response'"),
        MSG_WARNING.replace("'msg'", "'result'"),
    ])


def test_locals_a_blackboard_key_of_that_name_is_fine():
    assert _warnings("blackboard: {msg: {ok: true}}\nroot: {check: msg.ok}\n") == []


# -- 4. state machines load in linear time --------------------------------------------------
def _machine(n: int) -> str:
    states = "\n".join(f"      s{i}: {{always_success: {{}}}}" for i in range(n))
    moves = "\n".join(f"      - {{from: s{i}, to: s{i + 1}, on: SUCCESS}}" for i in range(n - 1))
    return f"root:\n  state_machine:\n    initial: s0\n    states:\n{states}\n    transitions:\n{moves}\n"


def _load_seconds(text: str) -> float:
    """Best of three, the collector paused: the test is about the loader's algorithm."""
    best = float("inf")
    for _ in range(3):
        gc.collect()
        gc.disable()
        try:
            start = time.process_time()
            load_string(text)
            best = min(best, time.process_time() - start)
        finally:
            gc.enable()
    return best


def test_state_machine_loading_is_linear_in_the_number_of_states():
    small, large = _load_seconds(_machine(2500)), _load_seconds(_machine(5000))
    # Quadratic (the old shadowing scan): about 4x. Linear: about 2x.
    assert large < 3 * small, (small, large)
    assert large < 3.0, large


def test_state_machine_a_shadowed_transition_is_still_found():
    with pytest.raises(TreeLoadError) as info:
        load_string(textwrap.dedent("""
            root:
              state_machine:
                states: {a: {always_success: {}}, b: {always_success: {}}}
                transitions:
                  - {from: "*", to: b, on: SUCCESS}
                  - {from: a, to: b, on: FAILURE}
                  - {from: a, to: a, on: SUCCESS}
        """))
    assert [d.message for d in info.value.errors] == [
        "transition 2 can never fire: transition 0 already handles SUCCESS of 'a'"]


def test_state_machine_transitions_by_source_keep_their_priority():
    tree = load_string(textwrap.dedent("""
        blackboard: {go: true}
        root:
          state_machine:
            states: {a: {wait: 10}, b: {always_success: {}}, c: {always_success: {}}}
            transitions:
              - {from: "*", to: c, when: {check: go}}
              - {from: a, to: b, when: {check: go}}
            final: {}
    """))
    tree.bind(clock=ManualClock())
    assert tree.tick() is SUCCESS
    assert tree.root.current == "c"  # "*" was listed first, so it wins over a -> b


# -- 5. repeated subtree uses among siblings -------------------------------------------------
SUBTREES = """
subtrees:
  pick: {sequence: [{always_success: {}}]}
  place: {always_success: {}}
"""


def test_subtree_uses_repeated_among_siblings_are_named_apart():
    tree = load_string(SUBTREES + "root: {sequence: [{subtree: pick}, {subtree: place}, {subtree: pick}, {subtree: {tree: pick}}]}")
    assert [c.name for c in tree.root.children] == ["pick", "place", "pick_2", "pick_3"]
    assert "sequence/pick_2/always_success_0" in [n.path for n in tree.nodes]
    tree.bind(clock=ManualClock())
    assert tree.tick() is SUCCESS


def test_subtree_uses_skip_names_a_sibling_takes():
    tree = load_string(SUBTREES + "root: {sequence: [{subtree: pick}, {always_success: {name: pick_2}}, {subtree: pick}]}")
    assert [c.name for c in tree.root.children] == ["pick", "pick_2", "pick_3"]
    tree = load_string(SUBTREES + "root: {fallback: [{always_failure: {name: pick}}, {subtree: pick}]}")
    assert [c.name for c in tree.root.children] == ["pick", "pick_2"]


def test_subtree_uses_explicitly_named_alike_are_still_refused():
    with pytest.raises(TreeLoadError, match="two children of 'sequence' are named 'left'"):
        load_string(SUBTREES + "root: {sequence: [{subtree: {tree: pick, name: left}}, {subtree: {tree: place, name: left}}]}")
    with pytest.raises(TreeLoadError, match="are named 'a'"):
        load_string("root: {sequence: [{always_success: {name: a}}, {always_failure: {name: a}}]}")
