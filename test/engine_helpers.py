"""Shared helpers for the pure-engine tests (no ROS anywhere).

The tests describe a tree in YAML (or build it in Python), tick it with a
:class:`Harness`, and compare, tick by tick:

* the *row*: every node's status from ``tree.statuses()`` as one letter each, in
  tree order (parents before children, left to right), ``S``/``F``/``R`` and ``-``
  for IDLE; that is the row of the py_trees-style table written above each test;
* ``harness.ticked``: the names of the nodes ticked during that tick, in order;
* ``harness.halted``: the names of the nodes halted during that tick (reported by
  ``tree.traced``: RUNNING nodes only, deepest first).

After every tick and halt the harness also checks the engine-wide invariant that
no node is left RUNNING under a parent that is not RUNNING.
"""
from __future__ import annotations

import json
import textwrap
from typing import Any, Iterable

import pytest

import bt_ros
from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS, ManualClock, Status, Tree, load_string

LETTER = {SUCCESS: "S", FAILURE: "F", RUNNING: "R", IDLE: "-"}
STATUS_OF = {"S": SUCCESS, "F": FAILURE, "R": RUNNING}
_NAMES = {"S": "SUCCESS", "F": "FAILURE", "R": "RUNNING"}


# -- YAML builders -----------------------------------------------------------------
# Each returns a YAML flow mapping (valid inside any other YAML), so a tree reads as
# nested calls: control("sequence", "main", queue("a", "S"), queue("b", "R S")).

def _scalar(value: Any) -> str:
    return json.dumps(value)  # JSON is YAML flow syntax; strings come out quoted


def _options(name: str | None, options: dict[str, Any]) -> list[str]:
    parts = [] if name is None else [f"name: {name}"]
    parts += [f"{key}: {_scalar(value)}" for key, value in options.items()]
    return parts


def queue(name: str, script: str, then: str | None = None) -> str:
    """A status_queue leaf: ``queue("b", "R R S", then="F")``."""
    statuses = ", ".join(_NAMES[c] for c in script.split())
    parts = [f"name: {name}", f"queue: [{statuses}]"]
    if then is not None:
        parts.append(f"eventually: {_NAMES[then]}")
    return "{status_queue: {" + ", ".join(parts) + "}}"


def control(kind: str, name: str | None, *children: str, **options: Any) -> str:
    """A control node with children: ``control("parallel", "p", a, b, success_threshold=1)``."""
    parts = _options(name, options) + [f"children: [{', '.join(children)}]"]
    return "{" + kind + ": {" + ", ".join(parts) + "}}"


def decorator(kind: str, name: str | None, child: str, **options: Any) -> str:
    """A decorator with its one child: ``decorator("retry", "r", a, attempts=3)``."""
    parts = _options(name, options) + [f"child: {child}"]
    return "{" + kind + ": {" + ", ".join(parts) + "}}"


def leaf(kind: str, name: str | None = None, **options: Any) -> str:
    """Any leaf given by its fields: ``leaf("check", "ok", expr="x > 1")``."""
    return "{" + kind + ": {" + ", ".join(_options(name, options)) + "}}"


def tree_text(root: str, blackboard: dict[str, Any] | None = None) -> str:
    text = ""
    if blackboard is not None:
        text += f"blackboard: {json.dumps(blackboard)}\n"
    return text + f"root: {root}\n"


def load(text: str) -> Tree:
    return load_string(textwrap.dedent(text))


def load_errors(text: str) -> list[bt_ros.Diagnostic]:
    """The errors a tree text is rejected with (fails the test if it loads)."""
    try:
        load(text)
    except bt_ros.TreeLoadError as exc:
        assert exc.errors, "TreeLoadError without errors"
        return exc.errors
    raise AssertionError("the tree loaded, but it should have been rejected")


# -- ticking -----------------------------------------------------------------------

class Harness:
    """Ticks a tree with a ManualClock and records what each tick did."""

    def __init__(
        self,
        root: str | None = None,
        *,
        text: str | None = None,
        tree: Tree | None = None,
        blackboard: dict[str, Any] | None = None,
        clock: ManualClock | None = None,
    ) -> None:
        if tree is None:
            if text is None:
                assert root is not None
                text = tree_text(root, blackboard)
            tree = load(text)
        self.tree = tree
        self.clock = clock if clock is not None else ManualClock()
        tree.bind(clock=self.clock)
        self.paths = [n.path for n in tree.nodes]
        names = [n.name for n in tree.nodes]
        unique = len(set(names)) == len(names)
        # Report nodes by name when names are unique (they are in these tests).
        self._label = {n.path: (n.name if unique else n.path) for n in tree.nodes}
        self.ticked: list[str] = []
        self.halted: list[str] = []
        self.status: Status | None = None

    # -- actions ---------------------------------------------------------------
    def tick(self) -> str:
        """Tick once; returns the row of statuses afterwards."""
        ticked: list[str] = []
        halted: list[str] = []
        with self.tree.traced(
            on_tick=lambda n: ticked.append(self._label[n.path]),
            on_halt=lambda n: halted.append(self._label[n.path]),
        ):
            status = self.tree.tick()
        self.ticked, self.halted, self.status = ticked, halted, status
        assert status is self.tree.root.status, "tick() returned something else than root.status"
        assert isinstance(status, Status) and status is not IDLE
        self.check_invariants()
        return self.row()

    def tick_at(self, t: float) -> str:
        """Move the clock forward to ``t`` seconds, then tick."""
        self.clock.advance(t - self.clock.now)
        assert self.clock() == pytest.approx(t, abs=1e-12)
        return self.tick()

    def halt(self) -> str:
        ticked: list[str] = []
        halted: list[str] = []
        with self.tree.traced(
            on_tick=lambda n: ticked.append(self._label[n.path]),
            on_halt=lambda n: halted.append(self._label[n.path]),
        ):
            self.tree.halt()
        assert ticked == [], f"halting ticked {ticked}"
        self.ticked, self.halted = ticked, halted
        self.check_invariants()
        return self.row()

    # -- views -----------------------------------------------------------------
    def row(self) -> str:
        """Every node's status (tree.statuses()) as letters, in tree order."""
        statuses = self.tree.statuses()
        assert list(statuses) == self.paths or set(statuses) == set(self.paths)
        return " ".join(LETTER[statuses[p]] for p in self.paths)

    def node(self, name: str) -> bt_ros.Node:
        for n in self.tree.nodes:
            if n.name == name or n.path == name:
                return n
        raise KeyError(name)

    def check_invariants(self) -> None:
        for n in self.tree.nodes:
            if n.status is not RUNNING:
                running = [c.path for c in n.children if c.status is RUNNING]
                assert not running, (
                    f"{n.path} is {n.status.name} but its children {running} are still RUNNING"
                )


def run(harness: Harness, ticks: int) -> list[str]:
    """Tick ``ticks`` times; returns the rows."""
    return [harness.tick() for _ in range(ticks)]


# -- a leaf written in Python --------------------------------------------------------

class Probe(bt_ros.Leaf):
    """A stateful leaf that follows a script and records every hook call.

    ``script`` is a string of letters (``"R R S"``); each tick (on_start or
    on_running) takes the next one, across activations; the last one repeats.
    ``events`` (optionally shared between probes) collects ``(name, hook)`` pairs.
    """

    KIND = "probe"  # never registered: tests build these trees in Python

    def __init__(self, name: str, script: str = "S", events: list | None = None) -> None:
        super().__init__(name)
        self.script = [STATUS_OF[c] for c in script.split()]
        self.position = 0
        self.calls: list[str] = []
        self.events = events if events is not None else []

    def _record(self, hook: str) -> None:
        self.calls.append(hook)
        self.events.append((self.name, hook))

    def _next(self) -> Status:
        status = self.script[min(self.position, len(self.script) - 1)]
        self.position += 1
        return status

    def on_start(self) -> Status:
        self._record("start")
        return self._next()

    def on_running(self) -> Status:
        self._record("running")
        return self._next()

    def on_halt(self) -> None:
        self._record("halt")


def programmatic(root: bt_ros.Node, clock: ManualClock | None = None) -> Harness:
    """A harness around a tree built in Python (``Tree(root)``)."""
    return Harness(tree=Tree(root), clock=clock)


def names(nodes: Iterable[bt_ros.Node]) -> list[str]:
    return [n.name for n in nodes]


def install_distribution(where: Any, name: str, modules: dict[str, str], entry_points: dict[str, str]) -> None:
    """Write a real (tiny) installed distribution into the folder ``where``: the modules and
    a ``*.dist-info`` with entry_points.txt for the ``bt_ros.leaves`` group, which
    importlib.metadata finds exactly as it finds pip-installed packages once ``where`` is
    on sys.path (the caller prepends it, e.g. with monkeypatch.syspath_prepend)."""
    from bt_ros.registry import ENTRY_POINT_GROUP

    for module, source in modules.items():
        (where / f"{module}.py").write_text(source)
    info = where / f"{name.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    lines = "".join(f"{key} = {value}\n" for key, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{lines}")


class ScriptedBtcpp:
    """A BehaviorTree.CPP factory (behaviortreepy) whose ``Q_<name>`` leaves return a script of
    statuses ("S", "F", "R"), like bt_ros's ``status_queue``: the position carries over across
    activations. Stateful leaves (StatefulActionNode) report their halts; ``sync`` leaves are
    simple actions (ticked whenever their parent ticks them). ``ticked``/``halted`` collect
    names in order; clear them between ticks."""

    def __init__(self, leaves: dict[str, list[str]], sync: Iterable[str] = ()) -> None:
        import behaviortreepy as btcpp

        self.status_of = {"S": btcpp.NodeStatus.SUCCESS, "F": btcpp.NodeStatus.FAILURE,
                          "R": btcpp.NodeStatus.RUNNING}
        self.letter = {v: k for k, v in self.status_of.items()}
        self.factory = btcpp.BehaviorTreeFactory()
        self.ticked: list[str] = []
        self.halted: list[str] = []
        self._position = dict.fromkeys(leaves, 0)
        synchronous = set(sync)
        for name, script in leaves.items():
            step = self._stepper(name, script)
            if name in synchronous:
                self.factory.register_simple_action(f"Q_{name}", step)
            else:
                self.factory.register_simple_stateful_action(f"Q_{name}", step, step,
                                                             lambda node, name=name: self.halted.append(name))

    def _stepper(self, name: str, script: list[str]) -> Any:
        def step(node: object) -> object:
            self.ticked.append(name)
            index = self._position[name]
            self._position[name] += 1
            return self.status_of[script[min(index, len(script) - 1)]]
        return step
