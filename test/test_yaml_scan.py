"""yaml_scan's line scanner gives exactly what yaml_source's one-pass reader gives, or falls back.

The scanner reads the block-style subset of YAML that tree files use; on anything else
it raises ``_Unusual`` and the text is read with PyYAML. A wrong value or mark would be
a silent bug, so every text here is read both ways (``scan`` and ``_Loader.read_plain``)
and the two must agree on every value, type, mark, duplicate-key report and the budget
spent, unless the scanner fell back. The texts: every YAML file of the repository, the
README's YAML examples, bench_loading's trees, and seeded random trees (with mutations).
"""
from __future__ import annotations

import random
import re
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from bt_ros import yaml_scan, yaml_source
from bt_ros.yaml_source import MAX_YAML_DEPTH, Budget, LoadTimeout, MarkedDict, MarkedList, YamlProblem, parse

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from bench_loading import MIXES, make_tree  # noqa: E402

FELL_BACK = "fell back"


def _canon(value: Any) -> Any:
    """Every value with its type, every mark, in order (marks compared as tuples, style included)."""
    if isinstance(value, MarkedDict):
        assert type(value) is MarkedDict
        return ("map", tuple(value.mark), [(_canon(k), _canon(v), tuple(value.key_marks[k]), tuple(value.value_marks[k]))
                                           for k, v in value.items()], len(value.key_marks), len(value.value_marks))
    if isinstance(value, MarkedList):
        assert type(value) is MarkedList and len(value.item_marks) == len(value)
        return ("seq", tuple(value.mark), [(_canon(v), tuple(value.item_marks[i])) for i, v in enumerate(value)])
    return (type(value).__name__, repr(value))


def _scanned(text: str, nodes: int = yaml_source.MAX_YAML_NODES) -> Any:
    budget = Budget(nodes=nodes)
    try:
        data, duplicates = yaml_scan.scan(text, budget)
    except yaml_source._Unusual:
        assert budget.nodes == nodes  # nothing spent when falling back
        return FELL_BACK
    return _canon(data), duplicates, budget.nodes


def _read_plain(text: str, nodes: int = yaml_source.MAX_YAML_NODES) -> Any:
    budget = Budget(nodes=nodes)
    loader = yaml_source._Loader(text, budget)
    try:
        data = loader.read_plain()
    except yaml_source._Unusual:
        return "unusual"
    finally:
        loader.dispose()
    return _canon(data), loader.duplicates, budget.nodes


def _agree(text: str, nodes: int = yaml_source.MAX_YAML_NODES) -> bool:
    """True when the scanner read the text (and agreed), False when it fell back."""
    fast = _scanned(text, nodes)
    if fast == FELL_BACK:
        return False
    assert fast == _read_plain(text, nodes), text
    return True


# -- the repository's own YAML ---------------------------------------------------------
def _repo_files() -> list[Path]:
    files = {p for d in ("trees", "test", "bt_ros", "examples") for p in (ROOT / d).rglob("*.yaml")}
    files |= {p for d in ("trees", "test", "bt_ros", "examples") for p in (ROOT / d).rglob("*.yml")}
    return sorted(files)


def _readme_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```ya?ml\n(.*?)```", text, re.S)


def test_repository_yaml_files_agree_and_tree_files_take_the_scanner() -> None:
    files = _repo_files()
    assert len(files) > 10
    scanned = {p: _agree(p.read_text(encoding="utf-8")) for p in files}
    bundled = [p for p in files if p.is_relative_to(ROOT / "trees")]
    missed = [str(p.relative_to(ROOT)) for p in bundled if not scanned[p]]
    assert len(missed) <= len(bundled) // 10, missed  # most bundled trees must not fall back


def test_readme_examples_agree() -> None:
    blocks = _readme_blocks()
    assert blocks
    taken = sum(_agree(b) for b in blocks)
    assert taken >= len(blocks) // 2


@pytest.mark.parametrize("mix", MIXES)
def test_bench_loading_trees_take_the_scanner(mix: str) -> None:
    assert _agree(make_tree(mix, 500).yaml)
    assert _agree(make_tree(mix, 200, same_exprs=True).yaml)


EDGES = [
    "a: {b: 1,\n# comment\n  c: 2}\nroot: x\n", "root: {b: 1,\n\n  c: 2}\n", "root: [a,\n b]\n", "root:\n  k: [a,\n  b]\n",
    "root:\n  k: [a,\n   b]\n", "root:\n- a\n- b\nx: 1\n", "root:\n  - a\n  -\n  - b\n", "root: \n", "root:\nx:\n",
    "root: - \n", "root: 'a' # c\n", "root: x #c\n", "root: x#c\n", "root: [a, b] #c\n", "root: {a: b}#c\n",
    "root:\n  - - a\n    - b\n  - c\n", "root:\n  - - - a\n", "root:\n  -   - a\n      - b\n", "root: ---\n",
    "root: ...\n", "root: a ---\n", "---\nroot: 1\n", "# c\n---\nroot: 1\n", "\n---\nroot: 1\n", "root: a!\n",
    "'root': 1\n", '"root": 1\n', "root:    x   \n", "root  :  x\n", "root: [ ]\n", "root: { }\n", "root: [ a ]\n",
    "root: {a: [ ]}\n", "root: 0o17\n", "root: 1_000\n", "root: 1:20\n", "root: [1:20]\n", "root: {a: 1:20}\n",
    "root: 2001-12-14 21:59:43.10 -5\n", "root: [2001-12-14 21:59:43.10 -5]\n", "root: a\n  # c\n",
    "root:\n  a: 1\n # c\n  b: 2\n", "root:\n  - a: 1\n    b: 2\n  - c\n", "root:\n  - a:\n    - x\n  - b\n",
    "root:\n  a:\n  - x\n  b: 1\n", "root:\n  a:\n  - x\n  - y\n  c:\n    - z\n", "root:\n  -\n    a: 1\n",
    "root:\n  - \n    - a\n", "root: {a: {b: {c: {}}}}\n", "root: [[], [[]], {}]\n", "root: x\n\n\n", "root: x",
    "root:\n  - # c\n  - x\n", "root: # c\n  a: 1\n", "root:\n  a: # c\n  b: 1\n", "root:\n  - - # c\n  - x\n",
    "root: {a: 1} # {x: [\n", "root:\n  -  # c\n    a: 1\n", "root:\n  - a: 1 # c: d\n    b: 2\n",
    "root: [a, # c\n  b]\n", "root: {a: 1, # c\n  b: 2}\n", "root: {a: 1 # c\n  , b: 2}\n", "root: [\n  a,\n  b\n]\n",
    "root:\n  k: [\n    a\n  ]\n", "root:\n  k: [\n    a\n    ]\n",
]


@pytest.mark.parametrize("text", EDGES)
def test_edge_cases_agree(text: str) -> None:
    _agree(text)


def test_most_edge_cases_take_the_scanner() -> None:
    assert sum(_agree(text) for text in EDGES) >= len(EDGES) - 8


# -- seeded random trees ----------------------------------------------------------------
PLAIN_SCALARS = [
    "x", "always_success", "x + 1", "a b  c", "msg.data > 0.5", "not done", "a#b", "http://host/path", "a:b",
    "-x", "-", "--x", "x-", "a - b", "f(a)", "a=b", "0", "1", "-1", "+1", "12_000", "0x1F", "0o17", "017", "089",
    "0b101", "1:30", "190:20:30", "1.5", "-1.5e-3", "1e3", "5e-1", "1E+2", ".5", "5.", "+.5", "1_0.5", ".inf", "-.Inf",
    "+.INF", ".nan", ".NaN", "2001-12-14", "2001-12-14t21:59:43.10-05:00", "2001-12-14 21:59:43.10 -5",
    "true", "True", "TRUE", "false", "False", "yes", "no", "on", "off", "Yes", "y", "n", "Y", "~", "null", "Null",
    "NULL", "nil", "=", "a=", "<<", "x!", "a&b", "a*b", "a|b", "a>b", "a?", "a'b", 'a"b', "a%b", "a@b", "a]b",
    "a}b", "a[b", "a, b", "SUCCESS", "sensor_msgs/msg/BatteryState", "geometry_msgs::msg::Pose", "0.", "1__0",
    "9" * 30, "1_2:3", "x" * 40, "caf\u00e9", "\u65e5\u672c\u8a9e", "\U0001f600", "a\xa0b", "x\u3000y",
]
QUOTED_SCALARS = [
    "''", '""', "' '", "'x'", "'it''s'", "'a # b'", "'a: b'", "'#x'", "'x + 1'", "'{a}'", "'\\n'", "'1'", "'true'",
    '"x"', '"a\\"b"', '"a\\\\b"', '"a\\nb"', '"\\t"', '"a/b\\/c"', '"\\r"', '"\\0"', '"a # b"', '"1"', '"~"',
    '"\\x41"', '"\\u00e9"', '"\\e"', '"a\\ b"', "'a''''b'", '"${x}"', "'\u00e9t\u00e9'", '"\u65e5 \u672c"',
]
KEYS = ["root", "sequence", "a", "b", "my key", "x.y", "1", "1.0", "true", "on", "~", "null", "-k", "k-", "a#b",
        "'quoted key'", '"dq key"', "'a: b'", "''", "0x10", "2001-12-14", "k", "k", "name", "<<", "=", "a:b", "a b", "cl\u00e9"]
# flow texts written as they are, many of them odd or wrong
FLOWS = ["{a: }", "{a}", "[a, ]", "{a: 1,}", "[,]", "{: a}", "[a b]", "{a: b: c}", "[[a], {b: c}]", "{a: [b, {c: d}]}",
         "{'a': \"b\"}", "{a: 'b' }", "{ a : b }", "[ a , b ]", "{a:b}", "{a: b}#c", "[a]]", "[[a]", "{a: [b}]",
         "{a: b, a: c}", "[a: b]", "{a: {b: {c: [d, [e]]}}}", "[-1, - 1, -a]", "{x: y} # c", "{a:b: c}", "[a:b, c]",
         "{a: 1}  ", "[]", "{}", "[{}, []]", "{? a: b}", "{a: &x b}", "[*x]", "{a: !t b}", "[a, 'b''c', \"d\\\"e\"]"]
COMMENTS = ["", "", "", "", " # c", "  #comment: with {stuff}", " #", "   ", " ", " # caf\u00e9 \u2615"]


class _Gen:
    """Writes a random YAML text (block and flow, all the forms above): its text is all that counts."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.lines: list[str] = []

    def scalar(self, flow: bool) -> str:
        r = self.rng.random()
        if r < 0.6:
            text = self.rng.choice(PLAIN_SCALARS)
            return text if not flow or self.rng.random() < 0.7 else text.replace(",", "")
        return self.rng.choice(QUOTED_SCALARS)

    def key(self) -> str:
        return self.rng.choice(KEYS)

    def tree(self, depth: int) -> Any:
        r = self.rng.random()
        if depth > 4 or r < 0.45:
            return ("s", self.scalar(False) if self.rng.random() < 0.95 else "")
        items = self.rng.randint(0, 4)
        if r < 0.75:
            return ("m", [(self.key(), self.tree(depth + 1)) for _ in range(items)])
        return ("l", [self.tree(depth + 1) for _ in range(items)])

    def flow(self, node: Any, indent: int) -> str:
        """One-line (sometimes multi-line, broken after commas) flow text."""
        kind, value = node
        if kind == "s":
            return self.scalar(True) or "x"
        sep = ", " if self.rng.random() < 0.8 else ","
        if self.rng.random() < 0.1:
            sep = ",\n" + " " * (indent + self.rng.randint(0, 6)) + ("# note\n" + " " * (indent + 3) if self.rng.random() < 0.3 else "")
        if kind == "m":
            parts = [f"{k}: {self.flow(v, indent)}" for k, v in value]
            return "{" + sep.join(parts) + "}"
        return "[" + sep.join(self.flow(v, indent) for v in value) + "]"

    def comment(self) -> str:
        return self.rng.choice(COMMENTS)

    def emit(self, prefix: str, node: Any, indent: int, item: bool) -> None:
        """``prefix`` is 'key:' or '-' at ``indent``; writes the node after it."""
        rng = self.rng
        kind, value = node
        if kind == "s":
            self.lines.append((f"{prefix} {value}" if value else prefix) + self.comment())
            return
        if not value or rng.random() < 0.25:
            flow = self.flow(node, indent + 1) if rng.random() < 0.85 else rng.choice(FLOWS)
            self.lines.append(f"{prefix} {flow}{self.comment()}")
            return
        if item and kind == "m" and rng.random() < 0.6:  # '- key: value' and the other keys below it
            pad = rng.choice([1, 1, 1, 2, 3])
            self.block(node, indent + 1 + pad, first=prefix + " " * pad)
            return
        if item and kind == "l" and rng.random() < 0.3:  # '- - x'
            self.block(node, indent + 2, first=prefix + " ")
            return
        self.lines.append(prefix + self.comment())
        if rng.random() < 0.1:
            self.lines.append(" " * rng.randint(0, 8) + rng.choice(["# between", "", "#"]))
        step = 0 if (kind == "l" and not item and rng.random() < 0.4) else rng.choice([1, 2, 2, 2, 4])
        self.block(node, indent + step)

    def block(self, node: Any, indent: int, first: str = "") -> None:
        kind, value = node
        for n, entry in enumerate(value):
            lead = first if n == 0 and first else " " * indent
            if kind == "m":
                key, child = entry
                self.emit(f"{lead}{key}{' ' if self.rng.random() < 0.05 else ''}:", child, indent, item=False)
            else:
                self.emit(lead + "-" + " " * (self.rng.random() < 0.1), entry, indent, item=True)

    def document(self) -> str:
        rng = self.rng
        top = ("m", [("root", self.tree(1))] + [(self.key(), self.tree(1)) for _ in range(rng.randint(0, 3))])
        if rng.random() < 0.2:
            self.lines.append("# a tree")
        if rng.random() < 0.1:
            self.lines.append("---")
        self.block(top, rng.choice([0, 0, 0, 1, 2]))
        text = "\n".join(self.lines)
        return text + ("\n" if rng.random() < 0.9 else "")


MUTATIONS = list(":-#'\"{}[], \t&*!|>?%@`\\\r\n") + ["\u00e9", "\u2028", "\x85", "  ", "- ", ": ", "---\n", "...\n"]


def _mutated(text: str, rng: random.Random) -> str:
    pos = rng.randrange(len(text) + 1)
    r = rng.random()
    if r < 0.4:
        return text[:pos] + rng.choice(MUTATIONS) + text[pos:]
    if r < 0.7:
        return text[:pos] + text[pos + 1:]
    lines = text.split("\n")
    i = rng.randrange(len(lines))
    lines[i] = (" " if r < 0.85 else "") + (lines[i][1:] if r >= 0.85 else lines[i])
    return "\n".join(lines)


def test_random_trees_agree_or_fall_back() -> None:
    rng = random.Random(20261215)
    texts = taken = 0
    mutants = mutants_taken = 0
    started = time.process_time()
    for _ in range(1200):
        text = _Gen(rng).document()
        texts += 1
        taken += _agree(text)
        for _ in range(3):
            mutants += 1
            mutants_taken += _agree(_mutated(text, rng))
    assert time.process_time() - started < 10
    # the generator writes forms the scanner leaves to PyYAML (\x escapes, '<<', odd keys, ...),
    # so many texts fall back; enough must be read for the comparison to mean something
    assert taken >= texts // 4, (taken, texts)
    assert mutants_taken >= mutants // 10, (mutants_taken, mutants)


# -- each form outside the subset falls back ---------------------------------------------
UNUSUAL = {
    "anchor": "root: &a x\n",
    "alias": "a: &a x\nroot: *a\n",
    "anchor on a collection": "root: &a\n  b: 1\n",
    "tag": "root: !!str 1\n",
    "local tag": "root: !x y\n",
    "literal block": "root: |\n  text\n",
    "folded block": "root: >\n  text\n",
    "multi-line plain": "root: a\n  b\n",
    "multi-line plain in a list": "root:\n  - a\n    b\n",
    "multi-line single-quoted": "root: 'a\n  b'\n",
    "multi-line double-quoted": 'root: "a\n  b"\n',
    "scalar in flow over lines": "root: {a: b\n  c}\n",
    "tab": "root:\n\tsequence: []\n",
    "tab in a value": "root: a\tb\n",
    "CR LF": "root: x\r\n",
    "line separator": "root: a\u2028b\n",
    "paragraph separator": "root: a\u2029b\n",
    "next line (NEL)": "root: a\x85b\n",
    "BOM inside": "root: a\ufeffb\n",
    "C1 control": "root: a\x9bb\n",
    "BOM": "\ufeffroot: x\n",
    "control character": "root: \x07\n",
    "complex key": "? root\n: x\n",
    "flow key": "{a: 1}: x\nroot: y\n",
    "merge key": "root: {<<: {a: 1}}\n",
    "merge key in block": "base: {a: 1}\nroot:\n  <<: {a: 2}\n",
    "value key": "root: =\n",
    "directive": "%YAML 1.1\n---\nroot: x\n",
    "two documents": "root: x\n---\nroot: y\n",
    "document end": "root: x\n...\n",
    "document start with content": "--- root: x\n",
    "document start after content": "root: x\n---\n",
    "top-level list": "- root\n",
    "top-level scalar": "root\n",
    "empty": "",
    "only comments": "# nothing\n",
    "odd indentation": "root:\n    a: 1\n  b: 2\n",
    "more indented after a value": "root: x\n  a: 1\n",
    "list after a value": "root: x\n- a\n",
    "second top-level node": "  root: x\nb: 1\n",
    "value on the next line": "root:\n  x\n",
    "unclosed flow": "root: {a: 1\n",
    "flow continued too little": "root:\n  a: {b: 1,\n  c: 2}\n",
    "trailing comma": "root: [a, b,]\n",
    "single-pair mapping in a flow list": "root: [a: b]\n",
    "flow map entry without a value": "root: {a, b: 1}\n",
    "flow map empty value": "root: {a: , b: 1}\n",
    "flow map last value empty": "root: {a: }\n",
    "flow list empty item": "root: [a, , b]\n",
    "JSON-style flow": 'root: {"a":1}\n',
    "text after a flow": "root: {a: 1} b\n",
    "escape not handled": 'root: "\\x41"\n',
    "unicode escape": 'root: "\\u00e9"\n',
    "mapping value in a value": "root: a: b\n",
    "list entry in a value": "root: - a\n",
    "reserved indicator": "root: @x\n",
    "key too long": "k" * 1100 + ": x\nroot: y\n",
    "huge number": "root: " + "9" * 5000 + "\n",
    "deep flow": "root: " + "[" * (MAX_YAML_DEPTH + 5) + "]" * (MAX_YAML_DEPTH + 5) + "\n",
    "long line": "root: " + "a " * 1500 + "\n",
    "long flow line": "root: [" + "a, " * 1000 + "b]\n",
    "long flow over lines": "root: [a,\n" + "  b,\n" * 3000 + "  c]\n",
    "deep flow, long line": "root: " + "[" * 100_000 + "\n",
    "error": "root: {a: b]\n",
    "unclosed quote": "root: 'x\n",
}


@pytest.mark.parametrize("text", UNUSUAL.values(), ids=UNUSUAL.keys())
def test_unusual_input_falls_back(text: str) -> None:
    assert _scanned(text) == FELL_BACK
    # and parse() still gives what the other readers give (data or the positioned error)
    try:
        parse(text)
    except YamlProblem:
        pass


def _nested(levels: int, flow: str = "x") -> str:
    return "root:\n" + "".join(" " * (i + 1) + "k:\n" for i in range(levels - 1)) + " " * levels + f"k: {flow}\n"


NESTINGS = {"block": _nested, "flow": lambda n: "root: " + "[" * n + "]" * n + "\n",
            "block and flow": lambda n: _nested(n - 5, "[" * 5 + "]" * 5)}


@pytest.mark.parametrize("form", NESTINGS)
def test_nesting_bound_is_where_read_plain_has_it(form: str) -> None:
    for levels in range(MAX_YAML_DEPTH - 3, MAX_YAML_DEPTH + 2):
        text = NESTINGS[form](levels)
        if _read_plain(text) == "unusual":
            assert _scanned(text) == FELL_BACK, levels
        else:
            assert _agree(text), levels
    assert _scanned(NESTINGS[form](MAX_YAML_DEPTH - 2)) != FELL_BACK
    with pytest.raises(YamlProblem, match="deeper than"):
        parse(NESTINGS[form](MAX_YAML_DEPTH + 2))


def test_node_budget_refuses_through_the_general_reader() -> None:
    text = make_tree("plain", 300).yaml
    spent = yaml_source.MAX_YAML_NODES - Budget().nodes
    assert spent == 0
    budget = Budget()
    yaml_scan.scan(text, budget)
    used = yaml_source.MAX_YAML_NODES - budget.nodes
    assert _agree(text, nodes=used)  # exactly enough
    assert _scanned(text, nodes=used - 1) == FELL_BACK
    with pytest.raises(YamlProblem, match="YAML values"):
        parse(text, budget=Budget(nodes=used - 1))


def test_deadline_stops_the_scanner() -> None:
    text = make_tree("plain", 3000).yaml
    with pytest.raises(LoadTimeout) as caught:
        yaml_scan.scan(text, Budget(deadline=time.monotonic() - 1, timeout_s=0.5))
    assert caught.value.mark.line > 1
    with pytest.raises(LoadTimeout):
        parse(text, budget=Budget(deadline=time.monotonic() - 1, timeout_s=0.5))


def test_parse_takes_the_scanner_first(monkeypatch: pytest.MonkeyPatch) -> None:
    text = make_tree("mixed", 200).yaml
    expected = parse(text, ("root",))

    def no_read_plain(self: Any) -> Any:
        raise AssertionError("read_plain was used")
    monkeypatch.setattr(yaml_source._Loader, "read_plain", no_read_plain)
    got = parse(text, ("root",))
    assert _canon(got[0]) == _canon(expected[0]) and got[1] == expected[1]
    with pytest.raises(yaml_source.NotATreeFile):
        parse("other: 1\n", ("root",))


def test_duplicate_keys_are_reported_with_the_later_mark() -> None:
    text = "root:\n  a: 1\n  b: {c: 1, c: 2}\n  a: [x]\n  1: p\n  1.0: q\n  true: r\n"
    assert _agree(text)
    data, duplicates = yaml_scan.scan(text, Budget())
    assert [(m, tuple(mark)) for m, mark in duplicates] == [
        ("duplicate key 'c' (the later value would silently win)", (3, 13, None)),
        ("duplicate key 'a' (the later value would silently win)", (4, 3, None)),
        ("duplicate key 1.0 (the later value would silently win)", (6, 3, None)),
        ("duplicate key True (the later value would silently win)", (7, 3, None)),
    ]
    assert data["root"]["a"] == ["x"] and data["root"][1] == "r"


# -- flow collections seen before are rebuilt from a template ------------------------------
QUOTED = ["'x'", "'x + 1 - 1'", "''", "'it''s'", "'a, b: {c}'", '"d\\"q"', '"a\\nb\\\\"', '""', "'#'", "'  '",
          '"x # y"', "'{a: b}'"]
# (shape, whether its lines after the second are rebuilt from a template)
SHAPES = [
    ("{values: {x: %s}}", True), ("{expr: %s, name: %s}", True), ("[%s, a, %s]", True),
    ("{a: [%s, {b: %s}], c: d}", True), ("[%s]", True), ("{a: {b: {c: [%s, [%s]]}}}", True),
    ("{queue: [SUCCESS, FAILURE]}", True), ("{}", False),
    ("{%s: 1}", False),  # a quoted key decides duplicates: read every time
    ("{a: %s}  # 'c'", False),  # a quote in the comment: the quotes are not all scalars
    ("{a: %s, a: %s}", False),  # duplicates: reported every time
    ("{a: it's, b: %s}", None),  # a quote in a plain scalar: whatever the template check says
]


@pytest.mark.parametrize(("shape", "templated"), SHAPES, ids=[s for s, _ in SHAPES])
def test_repeated_flow_shapes_agree_when_rebuilt(shape: str, templated: bool | None,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(shape)
    lines = ["root:", "  - x: 1"]
    for _ in range(40):
        values = tuple(rng.choice(QUOTED) for _ in range(shape.count("%s")))
        lines.append(f"  - {rng.choice(['set', 'check'])}:{' ' * rng.randint(1, 3)}" + shape % values)
    text = "\n".join(lines) + "\n"
    built = []
    original = yaml_scan._build

    def counted(*args: Any) -> Any:
        built.append(1)
        return original(*args)
    monkeypatch.setattr(yaml_scan, "_build", counted)
    assert _agree(text)
    if templated is not None:
        assert bool(built) == templated


def test_a_template_does_not_mix_up_quote_styles() -> None:
    text = "root:\n" + "".join(f"  - check: {{expr: {q}}}\n" for q in ["'a'", "'b'", '"c\\n"', "'d'", '"e"', "'f'"])
    assert _agree(text)
    data, _ = yaml_scan.scan(text, Budget())
    assert [item["check"]["expr"] for item in data["root"]] == ["a", "b", "c\n", "d", "e", "f"]
    assert [item["check"].value_mark("expr").style for item in data["root"]] == ["'", "'", '"', "'", '"', "'"]


LINE_SHAPES = ["- set: {values: {x: %s}}", "- %s: {a: %s}", "- k: %s", "- k: {a: %s}  # %s", "- {a: %s, b: [%s]}",
               "- - {a: %s}", "- k: [%s,\n      %s]", "- k: {a: 'x', b: %s}", "- %s", "- k: {%s: %s}"]


@pytest.mark.parametrize("shape", LINE_SHAPES)
def test_lines_that_differ_in_their_quotes_only_agree(shape: str) -> None:
    rng = random.Random(shape)
    lines = ["root:"]
    for _ in range(40):
        lines.append("  " + shape % tuple(rng.choice(QUOTED) for _ in range(shape.count("%s"))))
    assert _agree("\n".join(lines) + "\n")
