"""yaml_source's one-pass reader gives what the general reader (compose, then construct) gives.

Plain files are read in one pass from the C parser's events (when yaml_scan's line
scanner, tried first, leaves them); anything unusual is read again the general way. Both must agree on the data, every mark, alias sharing,
duplicate-key reports and every error, or a positioned message would change.
"""
from __future__ import annotations

from typing import Any

import pytest

from bt_ros import yaml_scan, yaml_source
from bt_ros.yaml_source import Budget, MarkedDict, MarkedList, YamlProblem, parse

TREE_KEYS = ("blackboard", "subtrees", "include", "root")

PLAIN = [
    "root: x\n",
    "root:\n  sequence:\n    - always_success: {}\n    - check: {expr: 'x > 1'}\n    - set: {values: {x: \"x + 1\"}}\n",
    "blackboard: {a: 1, b: 2.5, c: 1e3, d: 0x1f, e: .inf, f: ~, g: null, h: true, i: yes, j: on, k: 2001-12-14}\nroot: x\n",
    "root: {a: 1, a: 2, b: {c: 3, c: 4}}\n",
    "x: &a [1, 2]\ny: &b [*a, *a]\nroot: [*b, *b]\n",
    "base: &b {a: 1}\nroot: {x: *b, y: *b}\n",
    "root: &s 'text'\nother: *s\n",
    "root: {1: a, 1.0: b, true: c}\n",
    "root:\n  - |\n    literal\n    block\n  - >\n    folded\n  - \"dq\\tescaped\"\n  - 'single'\n",
    "root: [[[[[]]]]]\n",
    "subtrees:\n  t: {sequence: [{always_success: {}}]}\nroot: {subtree: t}\n",
    "# comment\nroot: x  # trailing\n",
    "root: {'': empty, ' ': space}\n",
    "a: 1\n",  # read in one pass; parse() then says it is not a tree file
]

UNUSUAL = [
    "",
    "---\n",
    "- 1\n",
    "root: !!str 5\n",
    "root: !!int x\n",
    "root: !foo bar\n",
    "root: {<<: {a: 1}, a: 2}\n",
    "base: &b {a: 1}\nroot: {<<: *b, c: 3}\n",
    "root: {a: 1, <<: [{b: 2}, {a: 3}]}\n",
    "root: {? [1]: 2}\n",
    "root: *x\n",
    "root: &a [*a]\n",
    "root: &a 1\nb: &a 2\n",
    "root: &a [&a 1]\n",
    "root: 1\n---\nroot: 2\n",
    "root: " + "[" * 350 + "]" * 350 + "\n",
    "root: " + "9" * 5000 + "\n",
    "root: !!set {a, b}\n",
    "root: {a: b\n",
    "root: \x01\n",
    "root: [=]\n",
]


def _canon(value: Any) -> Any:
    if isinstance(value, MarkedDict):
        return ("map", value.mark, [(_canon(k), _canon(v), value.key_mark(k), value.value_mark(k))
                                    for k, v in value.items()])
    if isinstance(value, MarkedList):
        return ("seq", value.mark, [(_canon(v), value.item_mark(i)) for i, v in enumerate(value)])
    return (type(value).__name__, repr(value))


def _outcome(text: str, tree_keys: tuple[str, ...] | None) -> Any:
    try:
        data, duplicates = parse(text, tree_keys, Budget(nodes=2000))
    except YamlProblem as exc:
        return ("error", type(exc).__name__, exc.message, exc.mark)
    return ("ok", _canon(data), duplicates)


def _no_scanner(monkeypatch: pytest.MonkeyPatch) -> None:
    """parse() without yaml_scan's line scanner, which it tries first (test_yaml_scan tests it)."""
    def unusual(text: str, budget: Budget) -> Any:
        raise yaml_source._Unusual
    monkeypatch.setattr(yaml_scan, "scan", unusual)


def _general_only(monkeypatch: pytest.MonkeyPatch) -> None:
    def unusual(self: Any) -> Any:
        raise yaml_source._Unusual
    _no_scanner(monkeypatch)
    monkeypatch.setattr(yaml_source._Loader, "read_plain", unusual)


@pytest.mark.parametrize("tree_keys", [TREE_KEYS, None], ids=["tree", "any"])
@pytest.mark.parametrize("text", PLAIN + UNUSUAL)
def test_one_pass_and_general_reader_agree(text: str, tree_keys: tuple[str, ...] | None,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    scanned = _outcome(text, tree_keys)  # the line scanner where it reads the text
    _no_scanner(monkeypatch)
    fast = _outcome(text, tree_keys)
    assert scanned == fast
    _general_only(monkeypatch)
    assert fast == _outcome(text, tree_keys)


@pytest.mark.parametrize("text", PLAIN)
def test_plain_files_take_the_one_pass_reader(text: str) -> None:
    loader = yaml_source._Loader(text, Budget())
    try:
        assert isinstance(loader.read_plain(), MarkedDict)
    finally:
        loader.dispose()


@pytest.mark.parametrize("text", [t for t in UNUSUAL if t])
def test_unusual_files_are_left_to_the_general_reader(text: str) -> None:
    loader = yaml_source._Loader(text, Budget())
    try:
        with pytest.raises(yaml_source._Unusual):
            loader.read_plain()
    finally:
        loader.dispose()


def test_aliases_share_one_object_and_keep_the_anchor_marks() -> None:
    data, _ = parse("x: &a [1, 2]\nroot: {p: *a, q: *a}\n", TREE_KEYS)
    root = data["root"]
    assert root["p"] is root["q"] is data["x"]
    assert root.value_mark("p") == root.value_mark("q") == data.value_mark("x")


def test_the_budget_is_spent_once_either_way() -> None:
    plain, merged = Budget(), Budget()
    parse("root: {a: [1, 2], b: c}\n", TREE_KEYS, plain)
    parse("root: {<<: {a: [1, 2]}, b: c}\n", TREE_KEYS, merged)  # read twice: counted once
    # every scalar, list and mapping counts once: 9 and 11 values
    assert yaml_source.MAX_YAML_NODES - plain.nodes == 9
    assert yaml_source.MAX_YAML_NODES - merged.nodes == 11
