"""The ``bt_ros`` command, run the way users run it (the installed console script)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from conftest import TREES

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")
MISSION = os.path.join(TREES, "examples", "mission.yaml")


def run(*args: str, cwd: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([BT_ROS, *args], capture_output=True, text=True, timeout=60, cwd=cwd, env=os.environ.copy())


@pytest.fixture()
def tree_file(tmp_path):
    def write(text: str, name: str = "t.yaml") -> str:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return str(path)
    return write


def test_validate_accepts_good_files_and_exits_zero():
    result = run("validate", MISSION)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("OK, 10 nodes")


def test_validate_reports_every_error_of_every_file_and_exits_one(tree_file):
    bad = tree_file("root: {sequence: [{chek: {}}, {wait: {seconds: x}}]}\n", "bad.yaml")
    result = run("validate", MISSION, bad)
    assert result.returncode == 1
    lines = result.stdout.splitlines()
    assert any(line.startswith(f"{bad}:1:20: error: [sequence] unknown node kind 'chek'") for line in lines), lines
    assert any(f"{bad}:1:48: error: [sequence/wait_1] 'seconds': expected a number" in line for line in lines), lines
    assert lines[-1] == f"{bad}: INVALID (2 errors)"
    assert any(line.endswith("OK, 10 nodes") for line in lines)


def test_show_draws_the_tree_with_the_seed_symbols(tree_file):
    path = tree_file("""
        root:
          sequence:
            name: main
            children:
              - fallback: [{check: "1"}, {always_success: {}}]
              - parallel: {success_threshold: 1, children: [{wait: 1}, {wait: 2}]}
    """)
    result = run("show", path)
    assert result.returncode == 0
    assert result.stdout.splitlines() == [
        "→ main",
        "    ├── ?",
        "    │   ├── check: 1",
        "    │   └── always_success",
        "    └── ⇒ 1/2",
        "        ├── wait: 1 s",
        "        └── wait: 2 s",
    ]
    ascii_lines = run("show", "--ascii", path).stdout.splitlines()
    assert ascii_lines[0] == "-> main" and ascii_lines[1] == "    |-- ?"


def test_dot_prints_a_graphviz_graph(tree_file):
    path = tree_file('root: {sequence: {name: main, children: [{check: {expr: "x == \\"a\\""}}, {retry: {attempts: 2, child: {always_success: {}}}}]}}\nblackboard: {x: a}\n')
    out = run("dot", path).stdout
    assert out.startswith("digraph tree {") and out.rstrip().endswith("}")
    assert 'n0 [label="→\\nmain", shape=box];' in out
    assert 'label="check_0\\nx == \\"a\\""' in out
    assert "n0 -> n1;" in out and "n2 -> n3;" in out
    if shutil.which("dot"):
        subprocess.run(["dot", "-Tsvg"], input=out, text=True, check=True, capture_output=True)


def test_tick_runs_until_the_root_finishes_and_exits_by_its_status():
    result = run("tick", MISSION)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "tick 1: RUNNING  running: mission/repeat_1/pick/move_to_object"
    assert "tick 23: SUCCESS" in lines
    assert "moving to object 3" in result.stderr


def test_tick_json_prints_one_stable_object_per_tick(tree_file):
    path = tree_file("""
        root:
          reactive_sequence:
            name: main
            children:
              - status_queue: {name: ok, queue: [SUCCESS, SUCCESS, FAILURE]}
              - wait: {name: w, seconds: 10}
    """)
    result = run("tick", path, "--json", "--ticks", "5")
    assert result.returncode == 1
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["tick"] for r in records] == [1, 2, 3]
    assert records[0] == {
        "tick": 1,
        "status": "RUNNING",
        "ticked": ["main", "main/ok", "main/w"],
        "halted": [],
        "statuses": {"main": "RUNNING", "main/ok": "SUCCESS", "main/w": "RUNNING"},
    }
    assert records[2]["ticked"] == ["main", "main/ok"]
    assert records[2]["halted"] == ["main/w"]
    assert records[2]["statuses"] == {"main": "FAILURE", "main/ok": "FAILURE", "main/w": "IDLE"}


def test_tick_exits_three_when_the_tree_is_still_running(tree_file):
    path = tree_file("root: {wait: 100}\n")
    result = run("tick", path, "--ticks", "3", "--period", "1")
    assert result.returncode == 3
    assert result.stdout.splitlines()[:3] == ["tick 1: RUNNING  running: wait", "tick 2: RUNNING  running: wait", "tick 3: RUNNING  running: wait"]


def test_tick_period_sets_the_simulated_clock(tree_file):
    path = tree_file("root: {wait: 1}\n")
    assert len(run("tick", path, "--json", "--period", "0.25").stdout.splitlines()) == 5
    assert len(run("tick", path, "--json", "--period", "1").stdout.splitlines()) == 2


def test_tick_reports_why_the_tree_failed(tree_file):
    path = tree_file('root: {sequence: [{check: {name: low, expr: "battery > 0.2"}}]}\nblackboard: {battery: 0.1}\n')
    result = run("tick", path)
    assert result.returncode == 1
    assert result.stdout.splitlines()[0] == "tick 1: FAILURE  failed at sequence/low: 'battery > 0.2' is false"


def test_tick_refuses_an_invalid_file_with_its_errors(tree_file):
    path = tree_file("root: {wiat: 1}\n")
    result = run("tick", path)
    assert result.returncode == 1
    assert "unknown node kind 'wiat' (did you mean 'wait'?)" in result.stderr


def test_schema_prints_the_shipped_json_schema():
    result = run("schema")
    assert result.returncode == 0
    schema = json.loads(result.stdout)
    assert schema["title"] == "bt_ros behavior tree file"


def test_usage_errors_exit_two():
    assert run("tick").returncode == 2
    assert run("frobnicate").returncode == 2
    assert run("tick", MISSION, "--ticks", "0").returncode == 2


def test_cli_library_file_is_called_a_library_by_show_dot_tick_and_render(tmp_path):
    library = os.path.join(TREES, "lib", "pick_place.yaml")
    assert run("validate", library).stdout.strip() == f"{library}: OK (a library of subtrees, for include:)"
    for args in (["show"], ["dot"], ["tick"], ["render", "-o", str(tmp_path / "x.svg")]):
        result = run(*args[:1], library, *args[1:])
        assert result.returncode == 1, (args, result.stderr)
        assert result.stdout == ""
        assert result.stderr.strip().splitlines()[-1] == (
            f"{library}: a library of subtrees (for include:), with no 'root:' for "
            f"'bt_ros {args[0]}' to use; include it from a tree file"), result.stderr
        assert "missing 'root:'" not in result.stderr
    assert not (tmp_path / "x.svg").exists()


def test_cli_library_file_without_subtrees_is_still_missing_its_root(tree_file):
    path = tree_file("blackboard: {a: 1}\n")
    result = run("show", path)
    assert result.returncode == 1
    assert "missing 'root:'" in result.stderr and "a library of subtrees" not in result.stderr


def test_cli_validate_says_1_node_not_1_nodes(tree_file):
    one, two = tree_file("root: {always_success: {}}\n", "one.yaml"), tree_file("root: {inverter: {child: {always_success: {}}}}\n", "two.yaml")
    assert run("validate", one, two).stdout.splitlines() == [f"{one}: OK, 1 node", f"{two}: OK, 2 nodes"]


def test_cli_schema_unwritable_output_is_one_line_and_exit_2(tmp_path):
    target = str(tmp_path / "missing_dir" / "x.json")
    result = run("schema", "-o", target)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == f"bt_ros schema: cannot write {target}: No such file or directory"
    assert "Traceback" not in result.stderr
    written = tmp_path / "ok.json"
    assert run("schema", "-o", str(written)).returncode == 0
    assert json.loads(written.read_text())["title"] == "bt_ros behavior tree file"
