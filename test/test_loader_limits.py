"""The load limits (nodes, depth, deadline) stop at the same node on the fast and general paths.

The fast path builds a control's children without going through ``_Loader.build`` (it makes
build's checks itself): these tests load trees that cross each limit at a sibling, both
ways (``bt_ros.loader.FAST_PATH`` off: the general path only), and compare the errors.
The limits are made small so that the trees stay small.
"""
from __future__ import annotations

import time

import pytest

from bt_ros import TreeLoadError, load_string
from bt_ros import loader as loader_module


def _errors(text: str, fast: bool, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    monkeypatch.setattr(loader_module, "FAST_PATH", fast)
    with pytest.raises(TreeLoadError) as info:
        load_string(text, "t.yaml")
    return [str(d) for d in info.value.errors]


def _both_ways(text: str, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    fast = _errors(text, True, monkeypatch)
    assert fast == _errors(text, False, monkeypatch)
    return fast


def _siblings(count: int) -> str:
    """A root sequence of ``count`` children, the kinds in turn (plans made by the first ones)."""
    kinds = ["always_success: {}", "status_queue: {queue: [SUCCESS]}", "sequence: [{always_failure: {}}]"]
    return "root:\n  sequence:\n" + "".join(f"    - {kinds[i % 3]}\n" for i in range(count))


@pytest.mark.parametrize("limit", [1, 5, 8, 9, 10, 16])
def test_the_node_limit_is_reported_at_the_same_sibling_both_ways(limit, monkeypatch):
    monkeypatch.setattr(loader_module, "MAX_NODES", limit)
    (error,) = _both_ways(_siblings(12), monkeypatch)  # 12 children, 4 of them with a child: 17 nodes
    assert f"tree has more than {limit} nodes" in error


def test_a_tree_of_exactly_the_node_limit_loads(monkeypatch):
    monkeypatch.setattr(loader_module, "MAX_NODES", 17)
    assert len(load_string(_siblings(12)).nodes) == 17
    monkeypatch.setattr(loader_module, "MAX_NODES", 16)
    (error,) = _both_ways(_siblings(12), monkeypatch)
    assert error.startswith("t.yaml:14:18: ") and "more than 16 nodes" in error  # in the 12th child


@pytest.mark.parametrize("limit", [0, 1, 2])
def test_the_depth_limit_is_reported_at_the_same_siblings_both_ways(limit, monkeypatch):
    monkeypatch.setattr(loader_module, "MAX_DEPTH", limit)
    text = "root:\n  sequence:\n    - always_success: {}\n    - sequence: [{sequence: [{always_success: {}}, {always_failure: {}}]}]\n"
    errors = _both_ways(text, monkeypatch)
    assert errors and all(f"tree nested deeper than {limit} levels" in e for e in errors)


def test_the_deadline_stops_at_the_same_sibling_both_ways(monkeypatch):
    """A clock that advances one second a reading: the load runs out at the same node."""
    text = _siblings(30)

    def errors(fast: bool) -> list[str]:
        now = [1000.0]

        def clock() -> float:
            now[0] += 1.0
            return now[0]

        monkeypatch.setattr(time, "monotonic", clock)
        monkeypatch.setattr(loader_module, "_monotonic", clock)
        try:
            limits = loader_module.LoadLimits(timeout_s=25.0)  # 2.5 s reserve: out of time after ~22 readings
            monkeypatch.setattr(loader_module, "FAST_PATH", fast)
            with pytest.raises(TreeLoadError) as info:
                load_string(text, "t.yaml", limits=limits)
            return [str(d) for d in info.value.errors]
        finally:
            monkeypatch.undo()

    fast = errors(True)
    assert fast == errors(False)
    (error,) = fast
    line = int(error.split(":")[1])
    assert 3 < line <= 32 and "25" in error  # at one of the children, naming the limit
