"""The README's trees and console samples are real, so the documentation cannot drift
from the format or from what the commands print.

* A ```yaml block with a ``root:`` is a whole tree: it must pass ``bt_ros validate``
  exactly as written (no stubs, nothing added, no warnings).
* A block whose first line is ``# fragment: ...`` is a list of nodes: each loads as the
  root of a tree, with the blackboard names and the subtrees it only mentions stubbed.
  A fragment with ``{...}`` placeholders (the format overview) is only parsed as YAML.
* A block whose first line is ``# node library ...`` is a BehaviorTree.CPP node library: it must
  parse with no problem (``bt_ros.btcpp.library.parse_library``).
* Every other ```yaml block is an error, so an incomplete snippet cannot pass unmarked.
* A ```console block whose commands are all ``bt_ros validate/show/tick`` is run (in a
  folder holding the README's ``# NAME.yaml`` snippets and the repository's ``trees/``),
  and its output must be exactly what the README shows, every line.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from bt_ros import TreeLoadError, load_string
from bt_ros.expressions import ExpressionError, compile_expression
from bt_ros.yaml_source import parse

from conftest import REPO

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")

with open(os.path.join(REPO, "README.md"), encoding="utf-8") as f:
    README = f.read()

BLOCKS = re.findall(r"```yaml\n(.*?)```", README, re.S)
CONSOLES = re.findall(r"```console\n(.*?)```", README, re.S)
# Names the fragments read (they show nodes of bigger trees).
BLACKBOARD = "blackboard: {battery: 1, picked: 0, goal: 3, door_open: false, estop: false, attempts: 0, goal_x: 1.0}\n"
FRAGMENT = "# fragment:"
NODE_LIBRARY = "# node library"


def _is_fragment(block: str) -> bool:
    return block.startswith(FRAGMENT)


LIBRARIES = [b for b in BLOCKS if b.startswith(NODE_LIBRARY)]
WHOLE = [b for b in BLOCKS if not _is_fragment(b) and b not in LIBRARIES and re.search(r"^root:", b, re.M)]
FRAGMENTS = [b for b in BLOCKS if _is_fragment(b)]
UNMARKED = [b for b in BLOCKS if not _is_fragment(b) and b not in WHOLE and b not in LIBRARIES]
SKETCHES = [b for b in FRAGMENTS if "{...}" in b]


def _stubs(text: str) -> str:
    """A ``subtrees:`` section defining every subtree a fragment names but does not define."""
    names = sorted(set(re.findall(r"\"?subtree\"?: \"?(\w+)", text)) - set(re.findall(r"^  (\w+):", text, re.M)))
    return "subtrees: {" + ", ".join(f"{n}: {{always_success: {{}}}}" for n in names) + "}\n" if names else ""


def _nodes(block: str) -> list[str]:
    """The nodes of a fragment: one per top-level key, or one per list item, as YAML."""
    data, _ = parse(block)
    items = data if isinstance(data, list) else [{k: v} for k, v in data.items()]
    return [json.dumps(item) for item in items]


LINES = [n for b in FRAGMENTS if b not in SKETCHES for n in _nodes(b)]


def _first_line(block: str) -> str:
    return block.strip().splitlines()[0][:50]


def test_readme_snippets_are_whole_trees_or_marked_fragments():
    assert len(WHOLE) >= 2 and len(LINES) >= 20 and SKETCHES
    assert not UNMARKED, "a yaml block with no root: must start with '# fragment: ...':\n" + "\n".join(
        _first_line(b) for b in UNMARKED)


def test_readme_whole_trees_pass_bt_ros_validate_as_written(tmp_path):
    names = []
    for i, block in enumerate(WHOLE):
        path = tmp_path / f"snippet_{i}.yaml"
        path.write_text(block, encoding="utf-8")
        names.append(path.name)
    result = subprocess.run([BT_ROS, "validate", *names], capture_output=True, text=True, timeout=60,
                            cwd=tmp_path, env=os.environ.copy())
    if "nav2_msgs" in result.stdout:  # an example for Nav2 users; nav2 is not installed here
        pytest.skip("needs nav2_msgs")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "warning" not in result.stdout + result.stderr, result.stdout
    for name in names:
        assert re.search(rf"^{name}: OK, \d+ nodes( \(uses ROS leaves\))?$", result.stdout, re.M), result.stdout


def test_readme_state_machine_snippet_is_a_whole_tree():
    """The state-machine example once named a subtree it did not define."""
    machine = [b for b in WHOLE if "state_machine:" in b]
    assert machine, "the README's state-machine example is no longer a whole tree"
    tree = load_string(machine[0], filename="README.md")
    assert tree.root.KIND == "state_machine"


@pytest.mark.parametrize("sketch", SKETCHES, ids=_first_line)
def test_readme_placeholder_fragments_are_yaml(sketch):
    data, _ = parse(sketch)  # alternative spellings of one kind repeat a key, by design
    assert isinstance(data, dict) and data


@pytest.mark.parametrize("line", LINES)
def test_every_node_of_a_readme_fragment_loads(line):
    text = BLACKBOARD + _stubs(line) + "root: " + line + "\n"
    try:
        load_string(text, filename="README.md")
    except TreeLoadError as exc:
        if "nav2_msgs" in str(exc):
            pytest.skip("needs nav2_msgs")
        raise


# -- console samples -------------------------------------------------------------------

def _sessions(block: str) -> list[tuple[str, list[str]]]:
    """(command, expected output lines) for each ``$ `` line of a console block."""
    sessions: list[tuple[str, list[str]]] = []
    for line in block.rstrip("\n").split("\n"):
        if line.startswith("$ "):
            sessions.append((line[2:], []))
        elif sessions:
            sessions[-1][1].append(line)
    return sessions


RUNNABLE = [b for b in CONSOLES
            if _sessions(b) and all(re.match(r"bt_ros (validate|show|tick) ", c) for c, _ in _sessions(b))]
SNIPPET_FILES = {m.group(1): b for b in BLOCKS if (m := re.match(r"# ([\w.-]+\.yaml)\n", b))}


def test_readme_has_the_console_samples_of_write_check_run():
    commands = [c for b in RUNNABLE for c, _ in _sessions(b)]
    assert "bt_ros validate door.yaml" in commands and "bt_ros tick door.yaml" in commands
    assert "bt_ros validate trees/examples/bad.yaml" in commands


@pytest.mark.parametrize("block", RUNNABLE, ids=lambda b: _sessions(b)[0][0])
def test_readme_console_sample_is_exactly_what_the_commands_print(block, tmp_path):
    for name, text in SNIPPET_FILES.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    os.symlink(os.path.join(REPO, "trees"), tmp_path / "trees")
    for command, expected in _sessions(block):
        result = subprocess.run([BT_ROS, *command.split()[1:]], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, timeout=60, cwd=tmp_path, env=os.environ.copy())
        assert result.stdout.rstrip("\n").split("\n") == expected, f"$ {command}\n{result.stdout}"


def test_readme_bad_yaml_sample_counts_its_errors_truthfully():
    (block,) = [b for b in RUNNABLE if "bad.yaml" in b]
    (_, output), = _sessions(block)
    errors = [line for line in output if ": error: " in line]
    assert output[-1] == f"trees/examples/bad.yaml: INVALID ({len(errors)} errors)"
    shown = {kind for kind, pattern in [
        ("did-you-mean kind", r"unknown node kind .*did you mean"),
        ("expression column", r"in expression .* at column \d+"),
        ("unknown field", r"has no field .*did you mean"),
        ("missing field", r" needs '"),
        ("threshold", r"success_threshold .* out of range"),
        ("unknown subtree", r"unknown subtree"),
        ("sibling names", r"sibling names must differ"),
        ("warning", r": warning: "),
    ] if any(re.search(pattern, line) for line in output)}
    assert len(shown) == 8, shown


# -- the columns the bad.yaml sample shows ---------------------------------------------

@pytest.mark.parametrize(("source", "column"), [("attempts <", 11), ("a and ", 6), ("x ==", 5), ("not", 4)])
def test_readme_bad_yaml_an_unfinished_expression_is_reported_at_its_end(source, column):
    with pytest.raises(ExpressionError) as info:
        compile_expression(source)
    assert str(info.value).endswith(f"at column {column}")


def test_readme_bad_yaml_a_refused_method_call_is_reported_at_the_method_name():
    with pytest.raises(ExpressionError) as info:
        compile_expression("__import__('os').system('ls')")
    assert "calling method 'system'" in str(info.value)
    assert str(info.value).endswith("at column 18")


def test_readme_bad_yaml_file_columns_point_at_the_mistake_inside_the_expression():
    line = '  guard: {expr: "attempts <", child: {check: {expr: "a.up()"}}}'
    with pytest.raises(TreeLoadError) as info:
        load_string(f"root:\n{line}\n", filename="t.yaml")
    at = {("syntax" if "syntax error" in d.message else "call"): (d.line, d.column) for d in info.value.errors}
    first = line.index('"attempts <"') + 2  # 1-based column of the expression's first character
    assert at["syntax"] == (2, first + len("attempts <"))
    assert at["call"] == (2, line.index('"a.up()"') + 2 + len("a."))


@pytest.mark.parametrize("block", LIBRARIES, ids=_first_line)
def test_readme_node_libraries_parse_without_a_problem(block):
    from bt_ros.btcpp.library import parse_library
    from bt_ros.registry import default_registry

    problems: list[str] = []
    nodes = parse_library(block, "README.md", lambda file, mark, message, *rest: problems.append(message),
                          default_registry())
    assert not problems and nodes


def test_readme_has_a_node_library_example():
    assert LIBRARIES
