"""Lazy marks: what the line scanner reads without marks gets, when asked, exactly the full marks.

``yaml_scan.scan`` builds a document's block collections (and the flow collections it
rebuilds from a template) without marks; the first read of any mark reads the text
again with every mark and copies them over (``yaml_source.LazyMarks``). A wrong mark
would be a wrong position in an error message, silently, so every text here is read
lazily and eagerly (``lazy=False``) and every mark is compared, whichever container
is asked first; and trees with mistakes are loaded with lazy and with eager scanning,
every error and warning text compared.
"""
from __future__ import annotations

import gc
import os
import random
import sys
from typing import Any

import pytest
import yaml
from test_loader_fast_path import _mutate, _node, _tree_snapshot
from test_yaml_scan import _canon, _Gen, _mutated, _readme_blocks, _repo_files

from bt_ros import TreeLoadError, load_string, yaml_scan
from bt_ros import loader as loader_module
from bt_ros.yaml_source import NOWHERE, Budget, LazyMarks, MarkedDict, MarkedList, _Unusual, parse

from conftest import REPO

sys.path.insert(0, os.path.join(REPO, "bench"))
from bench_loading import MIXES, make_tree  # noqa: E402

_own = object.__getattribute__


def _containers(value: Any) -> list[Any]:
    """Every MarkedDict / MarkedList under ``value``, parents first."""
    out, pending = [], [value]
    while pending:
        v = pending.pop()
        if type(v) is MarkedDict:
            out.append(v)
            pending.extend(reversed(list(v.values())))
        elif type(v) is MarkedList:
            out.append(v)
            pending.extend(reversed(v))
    return out


def _unread(container: Any) -> bool:
    try:
        _own(container, "mark")
    except AttributeError:
        return True
    return False


def _both(text: str, rng: random.Random) -> bool:
    """Reads ``text`` lazily and eagerly; asserts the same data, marks and duplicates. False: fell back."""
    full_budget = Budget()
    try:
        full, full_dups = yaml_scan.scan(text, full_budget, lazy=False)
    except _Unusual:
        with pytest.raises(_Unusual):
            yaml_scan.scan(text, Budget())
        return False
    budget = Budget()
    lazy, lazy_dups = yaml_scan.scan(text, budget)
    lazy_containers = _containers(lazy)
    if not lazy_dups:  # a duplicate key makes the scanner read with marks from the start
        assert _unread(lazy), text  # really lazy: the root has no marks until one is asked for
    # ask first for a mark of a container picked at random among those without (a flow read
    # the first time in its shape has its marks already); the fill starts from the root anyway
    first = rng.choice([c for c in lazy_containers if _unread(c)] or lazy_containers)
    first.item_marks if type(first) is MarkedList else first.key_marks  # noqa: B018 - the read is the point
    assert not any(_unread(c) for c in lazy_containers), text  # every one filled at once
    assert _canon(lazy) == _canon(full), text
    assert [(m, tuple(k)) for m, k in lazy_dups] == [(m, tuple(k)) for m, k in full_dups], text
    assert budget.nodes == full_budget.nodes, text
    return True


def test_repository_files_readme_and_bench_trees_get_the_full_marks() -> None:
    rng = random.Random(11)
    texts = [p.read_text(encoding="utf-8") for p in _repo_files()] + _readme_blocks()
    texts += [make_tree(mix, 300, same).yaml for mix in MIXES for same in (False, True)]
    taken = sum(_both(text, rng) for text in texts)
    assert taken >= len(texts) // 2, (taken, len(texts))


def test_random_texts_and_their_mutants_get_the_full_marks() -> None:
    rng = random.Random(20261215)
    texts = taken = 0
    for _ in range(500):
        text = _Gen(rng).document()
        for candidate in (text, _mutated(text, rng), _mutated(text, rng)):
            texts += 1
            taken += _both(candidate, rng)
    assert taken >= texts // 5, (taken, texts)


def test_a_clean_load_reads_no_mark_and_an_error_reads_them_once(monkeypatch: pytest.MonkeyPatch) -> None:
    fills: list[LazyMarks] = []
    original = LazyMarks.fill

    def counted(self: LazyMarks) -> None:
        if not self.filled:
            fills.append(self)
        original(self)

    monkeypatch.setattr(LazyMarks, "fill", counted)
    for mix in MIXES:
        assert len(load_string(make_tree(mix, 400).yaml).nodes) > 300
    uses = ("subtrees:\n  a:\n    sequence:\n      - always_success: {}\n      - wait: {seconds: 0}\n"
            "root:\n  sequence:\n    - subtree: a\n    - subtree: {tree: a, name: b}\n    - subtree:\n"
            "        tree: a\n    - check: 'true'\n")
    assert [n.path for n in load_string(uses).nodes][:3] == ["sequence", "sequence/a", "sequence/a/always_success_0"]
    assert fills == []  # the fast path never asked for a mark
    text = make_tree("plain", 400).yaml.replace("success_threshold: 4", "success_threshold: 9", 1)
    with pytest.raises(TreeLoadError) as caught:
        load_string(text, "t.yaml")
    assert len(fills) == 1
    eager_scan = yaml_scan.scan
    monkeypatch.setattr(yaml_scan, "scan", lambda t, b: eager_scan(t, b, lazy=False))
    with pytest.raises(TreeLoadError) as eager:
        load_string(text, "t.yaml")
    assert len(fills) == 1  # nothing lazy read this time
    line = next(i for i, ln in enumerate(text.split("\n"), 1) if "success_threshold: 9" in ln)
    assert [str(d) for d in caught.value.errors] == [str(d) for d in eager.value.errors]
    assert [d.line for d in caught.value.errors] == [line - 1]  # at the parallel's key, on the line before


def test_a_file_with_a_state_machine_is_read_with_its_marks_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Its parse hook reads positions of valid nodes too: read lazily, the text would be read twice."""
    fills: list[LazyMarks] = []
    original = LazyMarks.fill
    monkeypatch.setattr(LazyMarks, "fill", lambda self: (fills.append(self), original(self))[1])
    text = ("root:\n  sequence:\n    - state_machine:\n        initial: a\n        states:\n"
            "          a: {always_success: {}}\n          b:\n            wait: 0\n"
            "        final: {done: SUCCESS}\n        transitions:\n          - {from: a, to: b, on: SUCCESS}\n"
            "          - from: b\n            to: done\n            on: SUCCESS\n    - always_success: {}\n")
    eager = _outcome(text, "fsm.yaml")
    assert eager[0] == "tree" and fills == []  # no lazy document: nothing to fill
    quoted = text.replace("state_machine:", "'state_machine':")  # not recognised: read lazily, filled
    assert _outcome(quoted, "fsm.yaml") == eager and len(fills) == 1


def test_marks_asked_for_after_a_change_or_without_the_root() -> None:
    data, _ = parse("root:\n  sequence:\n    - always_success: {}\n    - wait: {seconds: 1}\n")
    seq = data["root"]["sequence"]
    seq[1]["wait"]["extra"] = 5  # a key the text does not have: its mark falls back to the mapping's
    assert seq[1]["wait"].key_mark("extra") == seq[1]["wait"].mark == (4, 13, None)
    assert seq.item_marks == [(3, 7, None), (4, 7, None)]
    data, _ = parse("root:\n  sequence:\n    - always_success: {}\n")
    orphan = data["root"]["sequence"][0]
    del data
    gc.collect()
    assert orphan.mark == NOWHERE and orphan.key_marks == {}  # its document is gone: no position, no crash
    assert orphan.key_mark("always_success") == NOWHERE


def test_duplicate_keys_are_reported_as_the_eager_scanner_reports_them() -> None:
    text = "root:\n  sequence:\n    - a: 1\n      a: 2\n    - {b: 1, b: 2}\n"
    lazy = yaml_scan.scan(text, Budget())
    eager = yaml_scan.scan(text, Budget(), lazy=False)
    assert _canon(lazy[0]) == _canon(eager[0])
    assert lazy[1] == eager[1] == [
        ("duplicate key 'a' (the later value would silently win)", (4, 7, None)),
        ("duplicate key 'b' (the later value would silently win)", (5, 14, None)),
    ]


def _outcome(text: str, name: str) -> Any:
    try:
        tree = load_string(text, name)
    except TreeLoadError as exc:
        return "errors", [str(d) for d in exc.errors], [str(d) for d in exc.warnings]
    return "tree", _tree_snapshot(tree) if tree is not None else None


@pytest.mark.parametrize("seed", range(3))
def test_trees_with_mistakes_load_alike_with_lazy_and_eager_marks(seed: int,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(seed)
    eager_scan = yaml_scan.scan
    kinds = {"tree": 0, "errors": 0}
    for i in range(60):
        root = _node(rng, 0)
        for _ in range(0 if i % 3 == 0 else rng.randint(1, 3)):
            _mutate(rng, root)
        document = {"blackboard": {"n": 0, "m": 1}, "subtrees": {"shared": _node(rng, 2)}, "root": root}
        if i % 4 == 0:
            del document["subtrees"]  # no subtree: a load that may read no mark at all
        # block style, leaves in flow style (as people write them), or block style throughout
        text = yaml.safe_dump(document, default_flow_style=None if i % 2 else False, sort_keys=False)
        name = f"lazy{seed}_{i}.yaml"
        for fast in (True, False):
            monkeypatch.setattr(loader_module, "FAST_PATH", fast)
            monkeypatch.setattr(yaml_scan, "scan", eager_scan)
            lazy = _outcome(text, name)
            monkeypatch.setattr(yaml_scan, "scan", lambda t, b: eager_scan(t, b, lazy=False))
            eager = _outcome(text, name)
            assert lazy == eager, text
        kinds[lazy[0]] += 1
        try:
            assert type(eager_scan(text, Budget())[0]) is MarkedDict  # the scanner read it (no fallback)
        except _Unusual:
            pytest.fail(f"the scanner fell back on a block-style tree:\n{text}")
    assert kinds["tree"] >= 10 and kinds["errors"] >= 10, kinds
