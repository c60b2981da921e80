"""The loader's fast path builds exactly what its general path builds, and reports nothing itself.

``_Loader.build`` takes a fast path for a node of a registered kind in its usual layout
with valid values, and goes back to the general path (which reports every problem) at
the first thing that is not so. These tests load the same text both ways
(``bt_ros.loader.FAST_PATH`` off: the general path only) and compare everything a load
gives: each node's class, name, path and attributes, the blackboard, the warnings, or
the errors with their positions. The inputs are the bundled trees, the benchmark's
trees and a few hundred generated trees, many of them almost valid.
"""
from __future__ import annotations

import enum
import glob
import json
import os
import random
import sys
from typing import Any

import pytest

from bt_ros import TreeLoadError, load_file, load_string
from bt_ros import loader as loader_module
from bt_ros.fields import INTEGER, NUMBER, STRING, Field
from bt_ros.node import Node
from bt_ros.registry import Registry, builtin_kinds
from bt_ros.spec import Category, NodeKind, Problem

from conftest import REPO, TREES

sys.path.insert(0, os.path.join(REPO, "bench"))
from bench_loading import make_tree  # noqa: E402


# -- loading both ways ---------------------------------------------------------------
def _outcome(load: Any, fast: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[str, Any]:
    monkeypatch.setattr(loader_module, "FAST_PATH", fast)
    try:
        tree = load()
    except TreeLoadError as exc:
        return "errors", ([str(d) for d in exc.errors], [str(d) for d in exc.warnings])
    if tree is None:  # a library file (no root): its subtrees were all valid
        return "library", None
    return "tree", _tree_snapshot(tree)


def both_ways(load: Any, monkeypatch: pytest.MonkeyPatch) -> tuple[str, Any]:
    """The outcome of ``load()`` on the fast path; fails unless the general path's is equal."""
    fast = _outcome(load, True, monkeypatch)
    general = _outcome(load, False, monkeypatch)
    assert fast == general
    return fast


def _tree_snapshot(tree: Any) -> Any:
    return {
        "nodes": [_node_snapshot(n) for n in tree.nodes],
        "blackboard": _snap(dict(tree.blackboard.data)),
        "warnings": [str(d) for d in tree.warnings],
        "needs_ros": [n.path for n in tree.needs_ros()],
    }


def _node_snapshot(node: Node) -> Any:
    attrs = {k: _snap(v) for k, v in sorted(vars(node).items()) if k not in ("parent", "children", "child")}
    return (type(node).__qualname__, node.name, node.path, node.NEEDS_ROS,
            [c.path for c in node.children], getattr(node.parent, "path", None), attrs)


def _snap(value: Any, depth: int = 0) -> Any:
    """A comparable picture of a node's attribute: nodes by path, functions by name."""
    if depth > 8:
        return "..."
    if value is None or isinstance(value, (bool, int, float, str, enum.Enum)):
        return value
    if isinstance(value, Node):
        return ("node", value.path)
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [_snap(v, depth + 1) for v in value])
    if isinstance(value, dict):
        return (type(value).__name__, [(_snap(k, depth + 1), _snap(v, depth + 1)) for k, v in value.items()])
    if isinstance(value, (set, frozenset)):
        return (type(value).__name__, sorted(repr(v) for v in value))
    if callable(value) and not hasattr(value, "__dict__") and not hasattr(type(value), "__slots__"):
        return ("callable", getattr(value, "__qualname__", type(value).__name__))
    fields: dict[str, Any] = {}
    for slot in getattr(type(value), "__slots__", ()):
        if hasattr(value, slot):
            fields[slot] = getattr(value, slot)
    fields.update(getattr(value, "__dict__", {}))
    if callable(value) and not fields:
        return ("callable", getattr(value, "__qualname__", type(value).__name__))
    return (type(value).__qualname__, [(k, _snap(v, depth + 1)) for k, v in sorted(fields.items())])


def count_general(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """How many nodes the general path builds from now on (a one-item list, counted up)."""
    calls = [0]
    general = loader_module._Loader._build_general

    def counted(self: Any, *args: Any) -> Any:
        calls[0] += 1
        return general(self, *args)

    monkeypatch.setattr(loader_module._Loader, "_build_general", counted)
    return calls


# -- bundled and benchmark trees -------------------------------------------------------
BUNDLED = sorted(glob.glob(os.path.join(TREES, "**", "*.yaml"), recursive=True)
                 + glob.glob(os.path.join(TREES, "**", "*.xml"), recursive=True))


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: os.path.relpath(p, TREES))
def test_every_bundled_tree_is_built_alike_both_ways(path, monkeypatch):
    library = os.path.basename(os.path.dirname(path)) == "lib"
    outcome, _ = both_ways(lambda: load_file(path, library=library), monkeypatch)
    assert outcome == ("errors" if os.path.basename(path) == "bad.yaml" else "library" if library else "tree")


@pytest.mark.parametrize("mix", ["plain", "scripts", "mixed"])
def test_the_benchmark_trees_are_built_alike_and_only_by_the_fast_path(mix, monkeypatch):
    text = make_tree(mix, 600).yaml
    outcome, snapshot = both_ways(lambda: load_string(text, "bench.yaml"), monkeypatch)
    assert outcome == "tree" and len(snapshot["nodes"]) == make_tree(mix, 600).nodes
    monkeypatch.setattr(loader_module, "FAST_PATH", True)
    general = count_general(monkeypatch)
    load_string(text, "bench.yaml")
    assert general[0] == 0  # every node of these trees is a usual one


def test_the_fast_path_builds_subtree_uses_shorthands_and_names(monkeypatch):
    text = ("subtrees:\n  t: {always_success: {}}\n"
            "root:\n  sequence: [{wait: 1}, {subtree: t}, {subtree: t}, {always_success: {name: ok}}]\n")
    monkeypatch.setattr(loader_module, "FAST_PATH", True)
    general = count_general(monkeypatch)
    tree = load_string(text, "t.yaml")
    # nothing goes the general way: not the two subtree uses (build() follows a use by name to
    # the subtree's body), not wait's shorthand, not a name
    assert general[0] == 0
    assert [n.path for n in tree.nodes] == ["sequence", "sequence/wait_0", "sequence/t", "sequence/t_2",
                                           "sequence/ok"]


SUBTREE_USES = [  # build() follows a use written as a name; every other case is the general path's
    "subtrees:\n  a: {subtree: b}\n  b: {subtree: a}\nroot: {subtree: a}\n",  # a cycle
    "subtrees:\n  a: {sequence: [{subtree: a}]}\nroot: {subtree: a}\n",  # a cycle inside
    "subtrees:\n  a: {wait: -1}\nroot: {sequence: [{subtree: a}, {subtree: a}]}\n",  # broken
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: ab}]}\n",  # unknown
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: a}, {subtree: {tree: a, name: x}}]}\n",
    "subtrees:\n  a: {always_success: {}}\n  b: {sequence: [{subtree: a}, {subtree: a}]}\n"
    "root: {sequence: [{subtree: b}, {subtree: b}, {subtree: a}]}\n",  # nested, named apart
    "subtrees:\n  a: {always_success: {name: me}}\nroot: {sequence: [{subtree: a}, {subtree: a}]}\n",  # twins
    "subtrees:\n  a: {always_success: {}}\nroot: {subtree: 7}\n",
    "subtrees:\n  a: {always_success: {}}\n  a: {always_failure: {}}\nroot: {subtree: a}\n",  # twice
    "root: {subtree: a}\n",  # no subtrees at all
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {tree: a, name: 'x/y'}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {tree: a, name: 5}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {tree: a, nmae: x}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {name: x}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {tree: [a]}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot: {sequence: [{subtree: {tree: a, name: x}}, {subtree: {tree: a, name: x}}]}\n",
    "subtrees:\n  a: {always_success: {}}\nroot:\n  sequence:\n    - subtree:\n        tree: a\n        name: first\n"
    "    - subtree: {tree: a}\n    - subtree: a\n",
]


STATUS_LISTS = ["[SUCCESS]", "[success, failure, running]", "[Success]", "[SUCCES]", "[1]", "[[SUCCESS]]",
                "[{a: 1}]", "[~]", "[SUCCESS, RUNNING, FAILURE, SUCCESS]", "[]", "SUCCESS", "{a: 1}", "[' SUCCESS']",
                "['SUCCESS', \"failure\"]", "[true]"]


@pytest.mark.parametrize("queue", STATUS_LISTS)
def test_status_lists_convert_alike_both_ways(queue, monkeypatch):
    """The fast path looks the usual spellings up itself (loader._statuses); anything else as fields.py does."""
    text = f"root:\n  sequence:\n    - status_queue: {{queue: {queue}, eventually: SUCCESS}}\n"
    outcome, _ = both_ways(lambda: load_string(text, "t.yaml"), monkeypatch)
    assert outcome == ("tree" if queue in ("[SUCCESS]", "[success, failure, running]", "[Success]",
                                           "[SUCCESS, RUNNING, FAILURE, SUCCESS]", "[]",
                                           "['SUCCESS', \"failure\"]") else "errors"), queue


@pytest.mark.parametrize("text", SUBTREE_USES)
def test_subtree_uses_load_alike_both_ways(text, monkeypatch):
    both_ways(lambda: load_string(text, "t.yaml"), monkeypatch)
    block = text.replace("{subtree: a}, {subtree: a}", "{subtree: a}")  # and read by the line scanner
    both_ways(lambda: load_string(block, "t.yaml"), monkeypatch)


# -- almost valid: errors, with their positions, as the general path reports them -----
NEAR_MISSES = [  # (text, its one error as bt_ros reported it before the fast path existed)
    ("root: {status_queue: {queue: [SUCESS]}}",
     "t.yaml:1:30: error: [status_queue] 'queue': 'SUCESS' is not a status (expected one of RUNNING, SUCCESS, FAILURE)"),
    ("root: {status_queue: {queue: []}}",
     "t.yaml:1:30: error: [status_queue] 'queue': an empty queue needs 'eventually'"),
    ("root: {always_success: {name: a/b}}",
     "t.yaml:1:31: error: [root] node name 'a/b' may not contain '/', '[', ']' or line breaks (they separate status paths)"),
    ("root: {always_success: {nmae: a}}",
     "t.yaml:1:25: error: [always_success] always_success has no field 'nmae' (did you mean 'name'?) (fields: name)"),
    ("root: {wait: -1}",
     "t.yaml:1:14: error: [wait] 'seconds': must be at least 0, got -1"),
    ("root: {wait: {seconds: 1, children: []}}",
     "t.yaml:1:27: error: [root] wait is a leaf and takes no children"),
    ("root: {sequence: {children: [{always_success: {}}], child: {always_success: {}}}}",
     "t.yaml:1:53: error: [root] sequence takes 'children', not 'child'"),
    ("root: {sequence: []}",
     "t.yaml:1:18: error: [root] sequence needs a non-empty list of children"),
    ("root: {inverter: {children: [{always_success: {}}]}}",
     "t.yaml:1:19: error: [root] inverter is a decorator and takes exactly one child under 'child:', got 'children' with 1 entries"),
    ("root: {parallel: {success_threshold: 3, children: [{always_success: {}}, {always_success: {}}]}}",
     "t.yaml:1:8: error: [parallel] success_threshold 3 is out of range for 2 children (1..2, or -1 for all)"),
    ("root: {sequence: [{always_success: {name: a}}, {always_failure: {name: a}}]}",
     "t.yaml:1:48: error: [sequence] two children of 'sequence' are named 'a'; sibling names must differ"),
    ("root: {set: {values: {_x: '1'}}}",
     "t.yaml:1:22: error: [set] 'values': '_x' is not a valid blackboard key (letters, digits and _, not starting with a digit or _)"),
    ("root: {check: 'x +'}",
     "t.yaml:1:19: error: [check] 'expr': syntax error: invalid syntax in expression 'x +' at column 4"),
    ("root: {log: {message: hi, level: loud}}",
     "t.yaml:1:34: error: [log] 'level': 'loud' is not one of 'debug', 'info', 'warning', 'error'"),
    ("root: {repeat: {count: 0, child: {always_success: {}}}}",
     "t.yaml:1:24: error: [repeat] 'count': must be at least 1 or -1, got 0"),
    ("root: {always_sucess: {}}",
     "t.yaml:1:8: error: [root] unknown node kind 'always_sucess' (did you mean 'always_success'?)"),
]


@pytest.mark.parametrize("text,expected", NEAR_MISSES, ids=[t for t, _ in NEAR_MISSES])
def test_an_almost_usual_node_is_reported_by_the_general_path_with_its_position(text, expected, monkeypatch):
    outcome, (errors, _) = both_ways(lambda: load_string(text, "t.yaml"), monkeypatch)
    assert outcome == "errors" and errors == [expected]


def test_a_failing_constructor_is_reported_alike_on_both_paths(monkeypatch):
    from bt_ros.composites import Parallel

    def broken(self: Any, *args: Any, **kwargs: Any) -> None:
        raise RuntimeError("no memory left")

    monkeypatch.setattr(Parallel, "__init__", broken)
    outcome, (errors, _) = both_ways(
        lambda: load_string("root: {sequence: [{parallel: [{always_success: {}}]}]}", "t.yaml"), monkeypatch)
    assert outcome == "errors"
    assert errors == ["t.yaml:1:20: error: [sequence/parallel_0] parallel could not be created: RuntimeError: no memory left"]


def test_reads_of_unknown_names_warn_alike_at_the_value(monkeypatch):
    text = "root:\n  sequence:\n    - check: 'ghost > 1'\n    - check: {expr: 'spook', name: c}\n"
    outcome, snapshot = both_ways(lambda: load_string(text, "t.yaml"), monkeypatch)
    assert outcome == "tree"
    assert snapshot["warnings"] == [  # the shorthand's at its value, the field's at the field's value
        "t.yaml:3:14: warning: [sequence/check_0] reads 'ghost', which is not on the initial blackboard and no node writes it",
        "t.yaml:4:21: warning: [sequence/c] reads 'spook', which is not on the initial blackboard and no node writes it",
    ]


# -- generated trees, valid and almost valid -----------------------------------------
LEAVES = ["always_success", "always_failure", "wait", "check", "set", "log", "status_queue", "script"]
CONTROLS = ["sequence", "fallback", "selector", "parallel", "reactive_sequence", "reactive_fallback",
            "sequence_with_memory"]
DECORATORS = ["inverter", "force_success", "force_failure", "repeat", "retry", "timeout", "delay",
              "precondition", "run_once", "pre_post", "guard"]


def _leaf(rng: random.Random, kind: str) -> Any:
    options: dict[str, Any]
    if kind == "wait":
        if rng.random() < 0.3:
            return {kind: rng.choice([0.5, 2, -1, "x"])}  # the shorthand
        options = {"seconds": rng.choice([0, 1.5, 3])}
    elif kind == "check":
        if rng.random() < 0.3:
            return {kind: rng.choice(["n > 1", "ghost", "n +"])}
        options = {"expr": rng.choice(["n >= 0", "n < 5 and m", "true"])}
    elif kind == "set":
        options = {"values": rng.choice([{"n": "n + 1"}, {"m": 2, "n": "m"}, {"n": "[1, 2]"}, {"l": [1, {"a": 2}]}])}
    elif kind == "log":
        options = {"message": rng.choice(["hi {n}", "plain"]), "level": rng.choice(["info", "warning"])}
    elif kind == "status_queue":
        options = {"queue": rng.choice([["SUCCESS"], ["RUNNING", "failure"], ["FAILURE", "SUCCESS"]])}
        if rng.random() < 0.3:
            options["eventually"] = "SUCCESS"
    elif kind == "script":
        options = {"steps": [{"n": "n + 1"}, {"m": 3}]}
    else:
        options = {}
    return {kind: options if options or rng.random() < 0.7 else None}


def _node(rng: random.Random, depth: int) -> Any:
    roll = rng.random()
    if depth >= 3 or roll < 0.5:
        return _leaf(rng, rng.choice(LEAVES))
    if roll < 0.8:
        kind = rng.choice(CONTROLS)
        children = [_node(rng, depth + 1) for _ in range(rng.randint(1, 4))]
        if rng.random() < 0.2 and any("subtree" not in c for c in children):
            children.append({"subtree": "shared"})
            children.append({"subtree": "shared"})
        options: dict[str, Any] = {}
        if kind == "parallel" and rng.random() < 0.6:
            options["success_threshold"] = rng.choice([1, -1, len(children)])
        if kind == "sequence_with_memory" and rng.random() < 0.5:
            options["btcpp"] = True
        if options or rng.random() < 0.3:
            return {kind: {**options, "children": children}}
        return {kind: children}
    kind = rng.choice(DECORATORS)
    options = {"child": _node(rng, depth + 1)}
    if kind in ("repeat", "retry"):
        options["count" if kind == "repeat" else "attempts"] = rng.choice([1, 3, -1])
    elif kind in ("timeout", "delay"):
        options["seconds"] = rng.choice([0.5, 2])
    elif kind in ("precondition", "guard"):
        options["if" if kind == "precondition" else "expr"] = "n >= 0"
    elif kind == "pre_post":
        options["success_if"] = "n > 3"
    return {kind: options}


def _mutate(rng: random.Random, node: Any) -> None:
    """One small mistake somewhere in ``node`` (or a name, which is no mistake)."""
    path: list[Any] = []
    while True:
        (kind, body), = node.items() if isinstance(node, dict) and len(node) == 1 else ((None, None),)
        kids = body if isinstance(body, list) else (body or {}).get("children") if isinstance(body, dict) else None
        child = body.get("child") if isinstance(body, dict) else None
        if kids and rng.random() < 0.6:
            path.append(node)
            node = rng.choice(kids)
            continue
        if child is not None and rng.random() < 0.6:
            node = child
            continue
        break
    if kind is None or kind == "subtree":
        return
    if not isinstance(body, dict):
        body = {"children": body} if isinstance(body, list) else {}
        node[kind] = body
    mistake = rng.randrange(12)
    if mistake == 0:
        body["bogus"] = 1
    elif mistake == 1:
        body["name"] = rng.choice(["a/b", "", 7, "x" * 120, "fine_name"])
    elif mistake == 2:
        body["children"] = rng.choice([[], [{"always_success": {}}]])
    elif mistake == 3:
        body["child"] = {"always_success": {}}
    elif mistake == 4:
        for key in list(body):
            if key not in ("children", "child"):
                body[key] = rng.choice(["text", -5, None, [1], {"a": 1}])
                break
        else:
            body["name"] = "dup"
    elif mistake == 5:
        node[kind + "x"] = node.pop(kind)
    elif mistake == 6:
        node["extra"] = {}
    elif mistake == 7 and path:
        parent_kids = next(iter(path[-1].values()))
        parent_kids = parent_kids if isinstance(parent_kids, list) else parent_kids.get("children", [])
        for kid in parent_kids[:2]:
            (k, b), = kid.items()
            if isinstance(b, dict):
                b["name"] = "twin"
            elif b is None:
                kid[k] = {"name": "twin"}
    elif mistake == 8:
        body.clear()
    elif mistake == 9 and kind == "status_queue":
        body["queue"] = rng.choice([[], ["SUCCES"], "SUCCESS"])
    elif mistake == 10:
        body["name"] = "n_" + str(rng.randrange(3))
    elif mistake == 11:
        node[kind] = rng.choice([[], "word", 3])


def _document(rng: random.Random, mistakes: int) -> str:
    root = _node(rng, 0)
    for _ in range(mistakes):
        _mutate(rng, root)
    document = {"blackboard": {"n": 0, "m": 1}, "subtrees": {"shared": _node(rng, 2)}, "root": root}
    return json.dumps(document, indent=1)  # JSON is YAML: one value a line, so positions differ


@pytest.mark.parametrize("seed", range(6))
def test_generated_trees_and_their_mistakes_load_alike_both_ways(seed, monkeypatch):
    rng = random.Random(seed)
    outcomes = {"tree": 0, "errors": 0}
    for i in range(60):
        text = _document(rng, mistakes=0 if i % 3 == 0 else rng.randint(1, 3))
        outcome, _ = both_ways(lambda text=text, name=f"gen{seed}_{i}.yaml": load_string(text, name), monkeypatch)
        outcomes[outcome] += 1
    assert outcomes["tree"] >= 10 and outcomes["errors"] >= 10, outcomes  # both kinds were compared


# -- plugin kinds: defaults, bounds, hooks that misbehave -------------------------------
class Probe(Node):
    """A plugin leaf that keeps what it was built with (its constructor has no defaults)."""

    def __init__(self, name: str, level: int, tag: str, mode: str, ratio: float) -> None:
        super().__init__(name)
        self.given = (level, tag, mode, ratio)

    def tick(self) -> Any:  # pragma: no cover - only loaded
        raise NotImplementedError


class Shouty(Field):
    """A Field subclass that converts on its own (the fast path must call it, not its type)."""

    def convert(self, raw: Any) -> Any:
        return str(super().convert(raw)).upper()


class OldStyle(Node):
    """A plugin declared the older way, whose check answers in the older forms."""

    KIND = "old_style"
    FIELDS = (Field("n", INTEGER, default=2),)

    @classmethod
    def check(cls, values: dict[str, Any], n_children: int) -> Any:
        n = values["n"]
        if n == 1:
            return ["n must not be 1"]
        if n == 3:
            return (("n", (), "n must not be 3"),)
        if n == 5:
            return ()  # no problems, but not a list
        return []

    def __init__(self, name: str, n: int) -> None:
        super().__init__(name)
        self.n = n

    def tick(self) -> Any:  # pragma: no cover - only loaded
        raise NotImplementedError


class Trusted(OldStyle):
    KIND = "trusted_style"


def _probe_registry() -> Registry:
    def check(values: dict[str, Any], n_children: int) -> Any:
        if values.get("level") == 13:
            return [Problem("13 is unlucky", "level")]
        if values.get("level") == 14:
            return None  # not a list: the general path says it could not check
        if values.get("level") == 15:
            raise ValueError("cannot count to 15")
        return []

    def create(name: str, values: dict[str, Any], children: list[Node]) -> Any:
        if values["ratio"] == 0.25:
            return "not a node"
        return Probe(name, values["level"], values["tag"], values["mode"], values["ratio"])

    def writes(values: dict[str, Any]) -> Any:
        return ["out"] if values["tag"] == "listy" else {"out_" + values["tag"]}

    registry = Registry(builtin_kinds())
    registry.register(NodeKind(
        "probe", Category.LEAF, create=create, aliases=("probe2",), needs_ros=True, check=check, writes=writes,
        fields=(Field("level", INTEGER, default=3, minimum=1, special=(-1,)),
                Field("tag", STRING, default="a", choices=("a", "b", "listy")),
                Shouty("mode", STRING, default="slow"),
                Field("ratio", NUMBER, default=0.5, argument="ratio")),
    ))
    registry.register(OldStyle)  # a plugin: its nodes are guarded
    registry.register(Trusted, trusted=True)  # built like bt_ros's own
    registry.register(NodeKind(  # a shorthand (say: TEXT) next to a field with a default
        "say", Category.LEAF, create=lambda name, values, children: Probe(name, 1, values["text"], values["mode"], 1.0),
        fields=(Field("text", STRING, required=True), Field("mode", STRING, default="slow"))))
    return registry


PROBES = [
    *(f"root: {{sequence: [{{old_style: {{n: {n}}}}}, {{trusted_style: {{n: {n}}}}}]}}" for n in range(1, 6)),
    "root: {sequence: [{old_style: {}}, {trusted_style: null}]}",
    "root: {say: mode}",  # the text is the other field's name: its default still applies
    "root: {say: 12}",
    "root: {probe: {}}",
    "root: {probe: null}",
    "root: {probe2: {level: 5, name: p}}",
    "root: {probe: {level: -1, tag: b, mode: quick, ratio: 2}}",
    "root: {sequence: [{probe: {}}, {probe2: {}}, {probe: {tag: b}}]}",
    "root: {probe: {level: 0}}",
    "root: {probe: {level: 13}}",
    "root: {probe: {level: 14}}",
    "root: {probe: {level: 15}}",
    "root: {probe: {tag: c}}",
    "root: {probe: {tag: listy}}",
    "root: {probe: {ratio: 0.25}}",
    "root: {probe: {mode: [1]}}",
    "root: {probe: 3}",
]


@pytest.mark.parametrize("text", PROBES)
def test_a_plugin_kind_loads_alike_both_ways(text, monkeypatch):
    registry = _probe_registry()
    outcome, result = both_ways(lambda: load_string(text, "t.yaml", registry=registry), monkeypatch)
    if text == "root: {probe: {}}":
        assert outcome == "tree"
        (node,) = result["nodes"]
        assert node[0] == "Probe" and node[6]["given"] == ("tuple", [3, "a", "slow", 0.5])  # the defaults, as declared
        assert result["needs_ros"] == ["probe"]
    if text == "root: {say: mode}":
        assert outcome == "tree" and result["nodes"][0][6]["given"] == ("tuple", [1, "mode", "slow", 1.0])


def test_a_plugin_kind_that_writes_a_list_fails_alike_both_ways(monkeypatch):
    registry = _probe_registry()
    outcome, (errors, _) = both_ways(
        lambda: load_string("root: {probe: {tag: listy}}", "t.yaml", registry=registry), monkeypatch)
    assert outcome == "errors" and "TypeError" in errors[-1]


class _Unchecked(Registry):
    """A registry subclass that hands out specs it never checked (the loader may be given one)."""

    def __init__(self, extra: dict[str, NodeKind]) -> None:
        super().__init__(builtin_kinds())
        self.extra = extra

    def get(self, kind: str) -> NodeKind | None:
        return self.extra.get(kind) or super().get(kind)


def _keeps(name: str, values: dict[str, Any], children: list[Node]) -> Node:
    node = Probe(name, 1, "a", "b", 1.0) if not children else children[0]
    node.given = (name, sorted(values))  # type: ignore[attr-defined]
    return node


@pytest.mark.parametrize("text", [
    "root: {named: {name: x}}", "root: {named: {children: [{always_success: {}}]}}",
    "root: {stringly: {}}", "root: {stringly: {child: {always_success: {}}}}",
])
def test_a_spec_no_registry_checked_loads_alike_both_ways(text, monkeypatch):
    registry = _Unchecked({
        "named": NodeKind("named", Category.LEAF, create=_keeps,
                          fields=(Field("name", STRING), Field("children", INTEGER))),
        "stringly": NodeKind("stringly", "leaf", create=_keeps),  # type: ignore[arg-type]
    })
    both_ways(lambda: load_string(text, "t.yaml", registry=registry), monkeypatch)
