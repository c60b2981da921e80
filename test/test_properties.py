"""Property tests: random trees from the catalogue behave, and the loader never
raises anything but its own error on random or mutated input."""
from __future__ import annotations

import os

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bt_ros import IDLE, RUNNING, ManualClock, TreeLoadError, load_string
from bt_ros.status import RESULTS

STATUS_NAMES = ["RUNNING", "SUCCESS", "FAILURE"]
EXPRESSIONS = ["x > 1", "not flag", "x % 3 == 0", "flag or x < 2", "missing > 1", "1 / (x - x)"]

leaf = st.one_of(
    st.builds(lambda q, e: {"status_queue": {"queue": q, "eventually": e}},
              st.lists(st.sampled_from(STATUS_NAMES), min_size=1, max_size=5), st.sampled_from(STATUS_NAMES)),
    st.just({"always_success": {}}),
    st.just({"always_failure": {}}),
    st.builds(lambda s: {"wait": {"seconds": s}}, st.sampled_from([0, 0.1, 0.25, 1.0])),
    st.builds(lambda e: {"check": {"expr": e}}, st.sampled_from(EXPRESSIONS)),
    st.builds(lambda v: {"set": {"values": {"x": v}}}, st.sampled_from(["x + 1", "x - 1", "0"])),
    st.builds(lambda v: {"set": {"values": {"flag": v}}}, st.sampled_from(["not flag", "true"])),
)


def _parallel(children: list, data) -> dict:
    n = len(children)
    m = data.draw(st.integers(1, n))
    f = data.draw(st.integers(1, n - m + 1))
    return {"parallel": {"success_threshold": m, "failure_threshold": f, "children": children}}


def extend(children_st):
    many = st.lists(children_st, min_size=1, max_size=4)
    controls = st.one_of(
        *[many.map(lambda c, k=k: {k: c}) for k in
          ("sequence", "reactive_sequence", "sequence_with_memory", "fallback", "reactive_fallback")],
        st.builds(lambda c, d: _parallel(c, d), many, st.data()),
    )
    decorators = st.one_of(
        *[children_st.map(lambda c, k=k: {k: {"child": c}}) for k in
          ("inverter", "force_success", "force_failure", "run_once")],
        st.builds(lambda c, n: {"repeat": {"count": n, "child": c}}, children_st, st.sampled_from([-1, 1, 2, 3])),
        st.builds(lambda c, n: {"retry": {"attempts": n, "child": c}}, children_st, st.sampled_from([-1, 1, 2, 3])),
        st.builds(lambda c, s: {"timeout": {"seconds": s, "child": c}}, children_st, st.sampled_from([0, 0.2, 1.0])),
        st.builds(lambda c, s: {"delay": {"seconds": s, "child": c}}, children_st, st.sampled_from([0, 0.2])),
        st.builds(lambda c, e: {"guard": {"expr": e, "child": c}}, children_st, st.sampled_from(EXPRESSIONS)),
    )
    return st.one_of(controls, decorators)


trees = st.recursive(leaf, extend, max_leaves=25)
actions = st.lists(st.sampled_from(["tick", "tick", "tick", "halt", "flip"]), min_size=1, max_size=30)


def build(spec: dict):
    text = yaml.safe_dump({"blackboard": {"x": 0, "flag": False}, "root": spec}, sort_keys=False)
    tree = load_string(text, filename="random.yaml")
    clock = ManualClock()
    tree.bind(clock=clock)
    return tree, clock


def halted_paths(into: list):
    """An on_halt callback that records the halted node's path in ``into``."""
    return lambda node: into.append(node.path)


def assert_consistent(tree) -> None:
    """No node that is not RUNNING has a RUNNING descendant; IDLE parents show IDLE children."""
    for node in tree.nodes:
        if node.status is not RUNNING:
            assert all(d.status is not RUNNING for d in node.iterate()), node.path
    statuses = tree.statuses()
    for node in tree.nodes:
        if statuses[node.path] is IDLE:
            assert all(statuses[d.path] is IDLE for d in node.iterate()), node.path


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees, actions)
def test_random_trees_only_return_valid_statuses_and_halting_leaves_nothing_running(spec, steps):
    tree, clock = build(spec)
    for step in steps:
        if step == "tick":
            status = tree.tick()
            assert status in RESULTS and status is tree.root.status
            assert_consistent(tree)
            clock.advance(0.1)
        elif step == "flip":
            tree.blackboard.set("flag", not tree.blackboard.get("flag"))
        else:
            running = {n.path for n in tree.nodes if n.status is RUNNING}
            halted: list[str] = []
            with tree.traced(on_tick=lambda n: None, on_halt=halted_paths(halted)):
                tree.halt()
                tree.halt()  # a second halt is a no-op
            assert sorted(halted) == sorted(running)  # every RUNNING node exactly once, nothing else
            for i, path in enumerate(halted):  # deepest first: no node before its descendants
                assert not any(p.startswith(path + "/") for p in halted[i + 1:]), (path, halted)
            assert all(n.status is not RUNNING for n in tree.nodes)
    tree.halt()
    assert all(n.status is not RUNNING for n in tree.nodes)


SAMPLES = [
    os.path.join(root, f)
    for root, _, files in os.walk(os.path.join(os.path.dirname(os.path.dirname(__file__)), "trees"))
    for f in files if f.endswith(".yaml")
]
SAMPLE_TEXTS = [open(p, encoding="utf-8").read() for p in sorted(SAMPLES)] or ["root: {always_success: {}}\n"]


def _loads_or_refuses(text: str) -> None:
    try:
        load_string(text, filename="fuzz.yaml")
    except TreeLoadError as exc:
        assert exc.errors and all(d.message for d in exc.errors)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=300))
def test_the_loader_raises_only_its_own_error_on_random_text(text):
    _loads_or_refuses(text)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SAMPLE_TEXTS), st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 8),
                                                          st.sampled_from(["", " ", ":", "-", "{", "}", "[", "]", "\n", "  ", "'", '"', "!!", "&a", "*a", "${", "__", "x", "0", "-1", "null"])),
                                                min_size=1, max_size=6))
def test_the_loader_raises_only_its_own_error_on_mutated_trees(text, edits):
    for pos, cut, insert in edits:
        pos %= len(text) + 1
        text = text[:pos] + insert + text[pos + cut:]
    _loads_or_refuses(text)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False), st.text(max_size=8),
              st.sampled_from(["sequence", "check", "child", "children", "root", "subtree", "expr", "retry", "attempts"])),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.sampled_from(["root", "sequence", "fallback", "child", "children", "name",
                                                             "retry", "attempts", "check", "expr", "subtrees", "subtree",
                                                             "blackboard", "include", "parallel", "success_threshold",
                                                             "wait", "seconds", "status_queue", "queue"]),
                                            inner, max_size=4)),
    max_leaves=30))
def test_the_loader_raises_only_its_own_error_on_random_structures(data):
    try:
        text = yaml.safe_dump(data)
    except yaml.YAMLError:
        return
    _loads_or_refuses(text)
