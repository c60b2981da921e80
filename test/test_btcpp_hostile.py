"""Hostile BehaviorTree.CPP XML: each case is bounded in time, refused (or warned about)
with a positioned message, and never echoes the file's content. Pure engine, no ROS."""
from __future__ import annotations

import time

import pytest

from bt_ros import TreeLoadError, load_string
from bt_ros.btcpp.importer import xml_document
from bt_ros.btcpp.xml_source import XmlProblem, parse
from bt_ros.loader import LoadLimits

HEAD = '<root BTCPP_format="4" main_tree_to_execute="M">'


def doc(body: str) -> str:
    return f'{HEAD}<BehaviorTree ID="M">{body}</BehaviorTree></root>'


def load_problems(text: str, **limits) -> tuple[list[str], list[str]]:
    """(errors, warnings) of loading ``text`` as t.xml."""
    try:
        tree = load_string(text, filename="t.xml", limits=LoadLimits(**limits))
    except TreeLoadError as exc:
        return [str(d) for d in exc.errors], [str(d) for d in exc.warnings]
    return [], [str(d) for d in getattr(tree, "warnings", [])]


def test_a_multi_megabyte_attribute_is_located_in_linear_time():
    # The start tag's end was found by a Python loop over every byte: seconds for 6 MB,
    # and the parse's clock is only looked at between elements.
    text = doc('<AlwaysSuccess name="' + "n" * 6_000_000 + '" />')
    start = time.monotonic()
    root = parse(text)
    assert time.monotonic() - start < 1.0
    leaf = root.children[0].children[0]
    assert (leaf.value_mark("name").line, leaf.value_mark("name").column) == (1, text.index('"n') + 1)


def test_quotes_inside_values_do_not_end_the_tag_early():
    root = parse(doc("""<Script code="x:='a>b'" name='q"uote>' />"""))
    leaf = root.children[0].children[0]
    assert leaf.attrs == {"code": "x:='a>b'", "name": 'q"uote>'}
    text = doc("""<Script code="x:='a>b'" name='q"uote>' />""")
    assert leaf.name_mark("name").column == text.index("name=") + 1


def _late_clock(monkeypatch) -> None:
    """The clock jumps an hour a few elements into the import, with thousands left."""
    import bt_ros.btcpp.importer as importer

    real_clock, real_parse = time.monotonic, importer.parse
    after_parse = [-1]  # clock readings since the parse (-1: still parsing)

    def parse_then_count(text, deadline=None):
        root = real_parse(text, None)
        after_parse[0] = 0
        return root

    def clock() -> float:
        if after_parse[0] >= 0:
            after_parse[0] += 1
        return real_clock() + (3600 if after_parse[0] > 10 else 0)

    monkeypatch.setattr(importer, "parse", parse_then_count)
    monkeypatch.setattr(importer.time, "monotonic", clock)


WIDE = doc("<Sequence>" + "<AlwaysSuccess/>" * 2_000 + "</Sequence>")


def test_a_timed_out_load_says_so_once(monkeypatch):
    _late_clock(monkeypatch)
    errors, _ = load_problems(WIDE)
    assert errors, "the load must fail"
    assert len(errors) <= 2, errors[:5]  # the import's timeout, and the loader's own


def test_xml_document_timeout_is_reported_once(monkeypatch):
    _late_clock(monkeypatch)
    _, problems = xml_document(WIDE, "t.xml")
    assert [p.message for p in problems] == ["importing the XML took too long"]


@pytest.mark.parametrize("data", [
    doc("<AlwaysSuccess/>").encode("utf-16-le"),
    doc("<AlwaysSuccess/>").encode("utf-16-be"),
])
def test_utf16_without_bom_is_refused_not_guessed(data):
    text = data.decode("utf-8")  # valid UTF-8: every other byte is NUL
    with pytest.raises(XmlProblem) as info:
        parse(text)
    assert "NUL" in info.value.message and "UTF-16" in info.value.message
    assert info.value.mark.line == 1


def test_a_nul_after_the_first_line_is_positioned():
    text = HEAD + '\n<BehaviorTree ID="M">\n  <AlwaysSuccess name="a\0b"/></BehaviorTree></root>'
    with pytest.raises(XmlProblem) as info:
        parse(text)
    assert (info.value.mark.line, info.value.mark.column) == (3, 25)


def test_text_inside_root_is_a_warning_and_never_quoted():
    text = HEAD + 'SECRET_TEXT_abc<BehaviorTree ID="M"><AlwaysSuccess/></BehaviorTree></root>'
    errors, warnings = load_problems(text)
    assert not errors
    assert any("text directly inside <root>" in w and w.startswith("t.xml:1:1:") for w in warnings), warnings
    assert not any("SECRET" in w for w in warnings)


@pytest.mark.parametrize("body, needle", [
    ('<AlwaysSuccess name="a&#0;b"/>', "invalid character"),
    ('<AlwaysSuccess name="a&#27;[31mb"/>', "invalid character"),
    ('<AlwaysSuccess name="a&#xD800;b"/>', "invalid character"),
    ('<Sleep msec="1" msec="2"/>', "duplicate attribute"),
    ('<Script code="x:=1"><![CDATA[ SECRET ]]></Script>', "holds text"),
    ('<AlwaysSuccess>SECRET</AlwaysSuccess>', "holds text"),
])
def test_malformed_or_odd_attributes_are_refused_without_echo(body, needle):
    errors, _ = load_problems(doc(body))
    assert errors and any(needle in e for e in errors), errors
    assert all(e.startswith("t.xml:1:") for e in errors), errors
    assert not any("SECRET" in e or "\x1b" in e for e in errors)


def test_a_yaml_file_named_xml_is_a_positioned_syntax_error():
    errors, _ = load_problems("root:\n  sequence:\n    - SECRET_KEY: hunter2\n")
    assert errors == ["t.xml:1:1: error: malformed XML: syntax error"]


NAV2_TREE = f"""{HEAD}
  <BehaviorTree ID="M">
    <RecoveryNode number_of_retries="6" name="NavigateRecovery">
      <PipelineSequence name="NavigateWithReplanning">
        <RateController hz="1.0">
          <AlwaysSuccess/>
        </RateController>
        <Sleep msec="oops"/>
      </PipelineSequence>
      <RoundRobin name="RecoveryActions">
        <AlwaysFailure/>
      </RoundRobin>
    </RecoveryNode>
  </BehaviorTree>
</root>"""


def test_nav2_control_nodes_are_named_with_the_built_ins_that_come_closest():
    # Nav2's RecoveryNode & co. are not BT.CPP built-ins: each says what it is and what to
    # write instead, and the branch under it is still checked (every problem at once).
    errors, _ = load_problems(NAV2_TREE)
    lines = NAV2_TREE.splitlines()

    def at(needle: str) -> str:
        row = next(i for i, line in enumerate(lines) if needle in line)
        return f"t.xml:{row + 1}:{lines[row].index(needle) + 1}:"

    for node, hint in [("RecoveryNode", "RetryUntilSuccessful"), ("PipelineSequence", "ReactiveSequence"),
                       ("RateController", "tick_rate_hz"), ("RoundRobin", "Fallback")]:
        found = [e for e in errors if f"{node} is a Nav2 node" in e]
        assert len(found) == 1 and found[0].startswith(at(f"<{node}")) and hint in found[0], (node, errors)
    assert any(e.startswith(at('oops')) and "msec" in e for e in errors), errors
    assert len(errors) == 5


def test_an_include_that_is_not_xml_is_refused_without_being_read(tmp_path, monkeypatch):
    # <include path="/etc/passwd"/>: refused by its name, and the file is never opened.
    import bt_ros.tree_files as tree_files

    opened: list[str] = []
    real_read = tree_files.read_text
    monkeypatch.setattr(tree_files, "read_text", lambda path: opened.append(path) or real_read(path))
    secret = tmp_path / "secret.yaml"
    secret.write_text("SECRET_TOKEN: hunter2\n")
    main = tmp_path / "main.xml"
    text = (f'<root BTCPP_format="4" main_tree_to_execute="M"><include path="{secret}"/>'
            '<BehaviorTree ID="M"><AlwaysSuccess/></BehaviorTree></root>')
    main.write_text(text)
    from bt_ros import load_file

    with pytest.raises(TreeLoadError) as info:
        load_file(str(main))
    errors = [str(d) for d in info.value.errors]
    assert errors == [f"{main}:1:{text.index(str(secret))}: error: an <include> in a BehaviorTree.CPP file must "
                      "name an .xml file (YAML trees include XML, not the other way round)"]
    assert str(secret) not in opened and opened  # the tree itself was read, the include never


def test_a_script_used_by_many_subtree_instances_is_parsed_once(monkeypatch):
    # 300 instances of a subtree whose Script is long: parsed once, translated per instance
    # (its keys are the instance's). Parsing it again per instance spent the load deadline.
    from bt_ros.btcpp import script

    parsers = [0]
    real = script._Parser

    def counting(text):
        parsers[0] += 1
        return real(text)

    monkeypatch.setattr(script, "_Parser", counting)
    code = "; ".join(f"k{i} := v + {i}" for i in range(60))
    uses = "".join(f'<SubTree ID="S" v="{{a{i}}}"/>' for i in range(300))
    text = (f'{HEAD}<BehaviorTree ID="M"><Sequence><Script code="{"; ".join(f"a{i}:=1" for i in range(60))}"/>'
            f'<Script code="{"; ".join(f"a{i}:=1" for i in range(60, 100))}"/>'
            f'<Script code="{"; ".join(f"a{i}:=1" for i in range(100, 160))}"/>'
            f'<Script code="{"; ".join(f"a{i}:=1" for i in range(160, 220))}"/>'
            f'<Script code="{"; ".join(f"a{i}:=1" for i in range(220, 280))}"/>'
            f'<Script code="{"; ".join(f"a{i}:=1" for i in range(280, 300))}"/>'
            f'{uses}</Sequence></BehaviorTree>'
            f'<BehaviorTree ID="S"><Script code="{code}"/></BehaviorTree></root>')
    script._PARSED.clear()
    tree = load_string(text, filename="t.xml")
    assert parsers[0] <= 8, parsers[0]  # the 6 scripts of M, S's script (and S as written)
    values = tree.blackboard.data
    assert len([k for k in values if k.endswith("__k59")]) == 0  # nothing ran yet: keys are written by ticks
    from bt_ros import ManualClock

    tree.bind(clock=ManualClock())
    tree.tick()
    assert sum(1 for k, v in tree.blackboard.data.items() if k.endswith("__k59") and v == 60) == 300


def test_a_bad_script_in_many_instances_is_reported_at_its_place():
    code = ";".join("x:=1" for _ in range(101))
    uses = "".join('<SubTree ID="S"/>' for _ in range(50))
    text = (f'{HEAD}<BehaviorTree ID="M"><Sequence>{uses}</Sequence></BehaviorTree>'
            f'<BehaviorTree ID="S"><Script code="{code}"/></BehaviorTree></root>')
    errors, _ = load_problems(text)
    column = text.index(code) + 1 + 500  # the 101st statement
    assert errors == [f"t.xml:1:{column}: error: Script: script has more than 100 statements (in its code, "
                      "at character 501)"]


def test_the_parse_clock_counts_attributes_too():
    # Elements with 199 attributes each cost ~200 times an empty one: the clock is read after
    # every 256 attributes' worth of work, not only every 256 elements.
    attrs = " ".join(f'a{i}="1"' for i in range(199))
    text = doc("<Sequence>" + f"<AlwaysSuccess {attrs}/>" * 300 + "</Sequence>")
    with pytest.raises(XmlProblem) as info:
        parse(text, deadline=time.monotonic() - 1)
    assert info.value.message == "reading the XML took too long"
    third = text.index("<AlwaysSuccess", text.index("<AlwaysSuccess", text.index("<AlwaysSuccess") + 1) + 1)
    assert info.value.mark.line == 1 and info.value.mark.column <= third + 1


def _chain(n: int, leaf: str = "<AlwaysSuccess/>", main_last: bool = False) -> str:
    trees = [f'<BehaviorTree ID="L{i}"><Inverter><SubTree ID="L{i + 1}"/></Inverter></BehaviorTree>' for i in range(n)]
    trees.append(f'<BehaviorTree ID="L{n}">{leaf}</BehaviorTree>')
    if main_last:
        trees.reverse()
    return '<root BTCPP_format="4" main_tree_to_execute="L0">' + "".join(trees) + "</root>"


def test_a_chain_of_subtrees_counts_each_instance_once():
    # Every tree was walked again as written with all it uses: 64 chained SubTrees counted
    # 64 * 65 / 2 = 2080 instances and were refused as "more than 2000 subtree instances".
    from bt_ros import ManualClock

    tree = load_string(_chain(64), filename="t.xml")
    tree.bind(clock=ManualClock())
    assert tree.tick().name == "SUCCESS"  # 64 inverters over a success


def test_subtrees_nested_past_the_bound_are_refused_at_the_subtree():
    # 1500 chained SubTrees: Python's recursion limit ended the import with "nested too
    # deeply to load" at 1:1; now the element that passes 200 levels is named.
    text = _chain(1500)
    errors, _ = load_problems(text)
    opening = '<BehaviorTree ID="L100">'
    at = text.index(opening) + len(opening)  # L_i's Inverter is level 2i + 1: L100's is level 201
    assert errors == [f"t.xml:1:{at + 1}: error: the tree is nested deeper than 200 levels, counting through "
                      "SubTrees (L0 -> L1 -> L2 -> ... -> L99 -> L100)"]
