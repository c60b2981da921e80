"""Every example tree does what its opening comment promises, and ends as it says.

* The trees without ROS leaves (``trees/examples/``) run with the installed ``bt_ros
  tick --json``; the comment's "Ends SUCCESS at tick N" is read from the file and
  compared with the run, and the blackboard is checked through the engine API.
* ``pick.yaml`` and ``pick_pregrasp.yaml`` run against the simulated robot
  (``bt_ros_sim`` in-process), as the README's "Try it against the simulated robot"
  suggests; test_pick_example.py covers them against scripted services.
* Every other example is run end to end by the test module named in ``RUN_BY``; a new
  file in ``trees/`` without an entry there (or without a promise) fails here.
"""
from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS, ManualClock, load_file, load_string

from conftest import HERE, REPO, TREES
from ros_helpers import RosHarness, SimInThread

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")

# Which test module runs each example to its outcome (beyond validating it).
RUN_BY = {
    "trees/battery_fsm.yaml": "test_battery_examples.py",
    "trees/battery_hfsm.yaml": "test_battery_examples.py",
    "trees/battery_reactive.yaml": "test_battery_examples.py",
    "trees/battery_sequence.yaml": "test_battery_examples.py",
    "trees/ci_pipeline.yaml": "test_examples.py",
    "trees/demo.yaml": "test_demo.py",
    "trees/patrol_guard.yaml": "test_examples.py",
    "trees/pick.yaml": "test_example_outcomes.py",
    "trees/pick_pregrasp.yaml": "test_example_outcomes.py",
    "trees/two_sensors.yaml": "test_examples.py",
    "trees/examples/bad.yaml": "test_readme.py",
    "trees/examples/mission.yaml": "test_example_outcomes.py",
    "trees/examples/open_door.yaml": "test_example_outcomes.py",
}


def opening_comment(path: str) -> str:
    """The comment lines a file starts with, without their '#'."""
    lines = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            if not line.startswith("#"):
                break
            lines.append(line[1:].strip())
    return " ".join(lines)


def test_every_example_tree_says_how_it_ends_and_is_run_by_a_test():
    found = sorted(os.path.relpath(p, REPO) for pattern in ("*.yaml", "examples/*.yaml")
                   for p in glob.glob(os.path.join(TREES, pattern)))
    assert found == sorted(RUN_BY), "add the new example to RUN_BY (and a test that runs it)"
    for name, module in RUN_BY.items():
        comment = opening_comment(os.path.join(REPO, name))
        assert re.search(r"\b(Ends|ends|does not load)\b", comment), f"{name}: its comment does not say how it ends"
        with open(os.path.join(HERE, module), encoding="utf-8") as f:
            assert os.path.basename(name) in f.read(), f"{module} does not run {name}"


# -- trees without ROS: bt_ros tick --------------------------------------------------------

def tick_json(path: str) -> tuple[int, list[dict]]:
    result = subprocess.run([BT_ROS, "tick", "--json", path], capture_output=True, text=True, timeout=30,
                            cwd=REPO, env=os.environ.copy())
    return result.returncode, [json.loads(line) for line in result.stdout.splitlines()]


def promised_end(path: str) -> tuple[str, int]:
    match = re.search(r"Ends (SUCCESS|FAILURE) at tick (\d+)", opening_comment(path))
    assert match, f"{path}: no 'Ends SUCCESS at tick N' in its comment"
    return match.group(1), int(match.group(2))


def run_engine(path_or_text: str, ticks: int = 100, period: float = 0.1):
    """Tick a tree on a ManualClock as ``bt_ros tick`` does; returns (status, ticks, tree)."""
    tree = load_file(path_or_text) if path_or_text.endswith(".yaml") else load_string(path_or_text)
    clock = ManualClock()
    tree.bind(clock=clock)
    for i in range(1, ticks + 1):
        status = tree.tick()
        if status is not RUNNING:
            return status, i, tree
        clock.advance(period)
    return status, ticks, tree


@pytest.mark.parametrize("name", ["examples/mission.yaml", "examples/open_door.yaml"])
def test_example_tree_ends_as_its_comment_says_under_bt_ros_tick(name):
    path = os.path.join(TREES, name)
    status, at = promised_end(path)
    code, records = tick_json(path)
    assert (records[-1]["status"], records[-1]["tick"]) == (status, at)
    assert code == (0 if status == "SUCCESS" else 1)
    assert all(r["status"] == "RUNNING" for r in records[:-1])


def test_mission_picks_three_objects_with_two_failed_grasps_first():
    status, ticks, tree = run_engine(os.path.join(TREES, "examples", "mission.yaml"))
    assert status is SUCCESS and ticks == 23
    assert tree.blackboard.data["picked"] == 3
    assert tree.blackboard.data["battery"] == pytest.approx(0.3)
    code, records = tick_json(os.path.join(TREES, "examples", "mission.yaml"))
    grasp = "mission/repeat_1/pick/retry_2/grasp"
    tries = [r["statuses"][grasp] for r in records if grasp in r["ticked"]]
    assert tries == ["FAILURE", "FAILURE", "SUCCESS", "SUCCESS", "SUCCESS"]  # later picks grasp at once


def test_open_door_opens_at_the_second_push_and_walks_through():
    status, ticks, tree = run_engine(os.path.join(TREES, "examples", "open_door.yaml"))
    assert status is SUCCESS and ticks == 7
    assert tree.blackboard.data == {"attempts": 2, "door_open": True, "pushes_needed": 2}
    s = tree.statuses()
    assert s["main/walk_through"] is SUCCESS
    # Re-checked on the later ticks: the open door is seen, and nothing pushes again.
    assert s["main/guard_0/retry/open_door/already_open"] is SUCCESS
    assert s["main/guard_0/retry/open_door/push_door"] is IDLE


def test_open_door_that_needs_more_pushes_than_the_retry_allows_fails_at_tick_2():
    with open(os.path.join(TREES, "examples", "open_door.yaml"), encoding="utf-8") as f:
        text = f.read()
    assert "pushes_needed: 2}" in text
    status, ticks, tree = run_engine(text.replace("pushes_needed: 2}", "pushes_needed: 3}"))
    assert status is FAILURE and ticks == 2
    assert tree.failure() == ("main/guard_0/retry", "all 2 attempts failed")
    assert tree.blackboard.data["attempts"] == 2 and tree.blackboard.data["door_open"] is False
    assert "pushes_needed: 3" in opening_comment(os.path.join(TREES, "examples", "open_door.yaml"))


# -- pick trees against the simulated robot ------------------------------------------------

FAST = dict(motion_time=0.2, gripper_time=0.01)


def run_on_sim(tree_name: str, timeout: float = 20.0, **sim_params):
    """Run a tree in a BtExecutor against bt_ros_sim; returns (status, sim events, tree, holding, position)."""
    with open(os.path.join(TREES, tree_name), encoding="utf-8") as f:
        text = f.read()
    with SimInThread(**sim_params) as sim, RosHarness(text) as h:
        h.spin_until(lambda: h.bt.state.runs >= 1, timeout=timeout)
        with sim.node.lock:
            holding, position = sim.node.holding, tuple(sim.node.position)
        return h.tree.root.status, [what for _, what in sim.events], h.tree, holding, position


def started(events: list[str]) -> list[str]:
    return [e.split(" started")[0] for e in events if " started" in e]


def test_pick_pregrasp_against_the_simulated_robot_as_the_readme_runs_it():
    status, events, tree, holding, position = run_on_sim("pick_pregrasp.yaml", timeout=25)  # the sim's defaults
    assert status is SUCCESS
    assert started(events) == ["move_to_object", "move_home"]
    assert "object grasped" in events and holding
    assert position == pytest.approx((0.0, 0.0), abs=0.05)  # home
    assert tree.statuses()["pick/ensure_pregrasp/pregrasp/correct"] is IDLE  # the pose was right


def test_pick_pregrasp_gives_up_after_three_corrections_on_the_simulated_robot():
    status, events, tree, holding, _ = run_on_sim("pick_pregrasp.yaml", pregrasp_miss_every=1, **FAST)
    assert status is FAILURE
    assert tree.failure() == ("pick/ensure_pregrasp", "all 3 attempts failed")
    assert started(events) == ["move_to_object"] * 4  # the approach and three corrections
    assert not any(e.startswith("grasp") for e in events) and not holding  # it never tried to grasp


def test_pick_against_the_simulated_robot_succeeds_and_fails_at_the_grasp_after_a_bad_approach():
    status, events, _, holding, _ = run_on_sim("pick.yaml", **FAST)
    assert status is SUCCESS and holding
    assert started(events) == ["move_to_object", "move_home"]
    status, events, tree, holding, _ = run_on_sim("pick.yaml", pregrasp_miss_every=1, **FAST)
    assert status is FAILURE and not holding
    assert tree.failure() == ("pick/close_gripper",
                              "gripper/close: response.success is false (grasp failed: object not between the fingers)")
    assert "grasp missed: not in the pre-grasp pose" in events
    assert started(events) == ["move_to_object"]


def test_readme_example_table_says_what_the_files_promise():
    with open(os.path.join(REPO, "README.md"), encoding="utf-8") as f:
        rows = re.findall(r"^\| \[examples/(\w+\.yaml)\].*ends (SUCCESS|FAILURE) at tick (\d+)", f.read(), re.M)
    assert {name for name, _, _ in rows} == {"mission.yaml", "open_door.yaml"}
    for name, status, tick in rows:
        assert promised_end(os.path.join(TREES, "examples", name)) == (status, int(tick)), name
