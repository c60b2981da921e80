"""Leaf kinds of one's own, registered through the ``bt_ros.leaves`` entry point.

The test installs a real (tiny) distribution on sys.path: a module and a
``*.dist-info`` folder with entry_points.txt, which importlib.metadata finds
exactly as it finds pip-installed packages.
"""
from __future__ import annotations

import sys

import pytest

from bt_ros import RUNNING, SUCCESS, ManualClock, TreeLoadError, load_string
from bt_ros.registry import Registry, RegistryError, builtin_classes

from engine_helpers import install_distribution

PLUGIN = '''
from bt_ros import Field, Leaf, RUNNING, SUCCESS
from bt_ros.fields import NUMBER, STRING

class Blink(Leaf):
    """Blinks for a while."""
    KIND = "blink"
    FIELDS = (Field("seconds", NUMBER, "how long", required=True, minimum=0),
              Field("colour", STRING, "LED colour", default="red", choices=("red", "green")))
    halts = 0

    def __init__(self, name, seconds, colour):
        super().__init__(name)
        self.seconds = seconds
        self.colour = colour

    def on_start(self):
        self.until = self.ctx.clock() + self.seconds
        return RUNNING

    def on_running(self):
        return SUCCESS if self.ctx.clock() >= self.until else RUNNING

    def on_halt(self):
        type(self).halts += 1

class Beep(Leaf):
    KIND = "beep"
    def on_running(self):
        return SUCCESS

KINDS = [Beep]
'''


@pytest.fixture()
def plugin_path(tmp_path, monkeypatch):
    install_distribution(tmp_path, "my-leaves", {"my_leaves": PLUGIN}, {
        "blink": "my_leaves:Blink", "more": "my_leaves:KINDS", "broken": "my_leaves:DoesNotExist"})
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("my_leaves", None)


def test_an_entry_point_leaf_is_usable_in_tree_files_with_checked_fields(plugin_path):
    registry = Registry(builtin_classes())
    problems = registry.load_entry_points()
    assert registry.get("blink") is not None and registry.get("beep") is not None
    assert len(problems) == 1 and "broken" in problems[0]  # reported, not fatal

    tree = load_string("root: {sequence: [{blink: {seconds: 0.2, colour: green}}, {beep: }]}", registry=registry)
    clock = ManualClock()
    tree.bind(clock=clock)
    assert tree.tick() is RUNNING
    clock.advance(0.2)
    assert tree.tick() is SUCCESS
    assert tree.nodes[1].colour == "green"

    with pytest.raises(TreeLoadError) as info:
        load_string("root: {blink: {seconds: -1, colour: blue, speed: 2}}", registry=registry)
    messages = [d.message for d in info.value.errors]
    assert any("'seconds': must be at least 0" in m for m in messages)
    assert any("'colour': 'blue' is not one of 'red', 'green'" in m for m in messages)
    assert any("blink has no field 'speed'" in m for m in messages)


def test_a_plugin_leaf_is_halted_like_any_other(plugin_path):
    registry = Registry(builtin_classes())
    registry.load_entry_points()
    tree = load_string("root: {blink: 5}", registry=registry)
    tree.bind(clock=ManualClock())
    tree.tick()
    tree.halt()
    assert sys.modules["my_leaves"].Blink.halts == 1


def test_without_the_plugin_the_kind_is_unknown():
    with pytest.raises(TreeLoadError, match="unknown node kind 'blink'"):
        load_string("root: {blink: 1}", registry=Registry(builtin_classes()))


def test_a_class_that_clashes_or_is_malformed_cannot_be_registered():
    from bt_ros.leaves import Check
    from bt_ros.node import Leaf

    registry = Registry(builtin_classes())
    clash = type("MyCheck", (Leaf,), {"KIND": "check"})
    with pytest.raises(RegistryError, match="already registered"):
        registry.register(clash)
    with pytest.raises(RegistryError, match="KIND"):
        registry.register(type("NoKind", (Leaf,), {}))
    with pytest.raises(RegistryError, match="FIELDS"):
        registry.register(type("BadFields", (Leaf,), {"KIND": "bad", "FIELDS": ("x",)}))
    with pytest.raises(RegistryError, match="not a bt_ros Node"):
        registry.register(object)  # type: ignore[arg-type]
    assert registry.get("check").node_class is Check  # type: ignore[union-attr]
