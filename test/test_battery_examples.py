"""The seed's battery example three ways, against the simulated robot: the battery
drops below 20 % while the robot is moving to the first object.

1. ``battery_sequence.yaml`` checks the battery when each pick starts: it finishes the
   pick it is in, and only then goes to charge.
2. ``battery_reactive.yaml`` re-checks on every tick: the move is abandoned (the dock
   motion preempts it) within one tick, the robot charges and picks again.
3. ``battery_fsm.yaml``, the hybrid state machine, does the same through a transition.
All three complete the mission (3 objects)."""
from __future__ import annotations

import os
import time

import pytest
from sensor_msgs.msg import BatteryState

from bt_ros import RUNNING, SUCCESS

from conftest import TREES
from ros_helpers import RosHarness, SimInThread

SIM = dict(battery_initial=0.35, battery_drain_rate=0.6, battery_idle_drain=0.0, battery_charge_rate=5.0,
           motion_time=0.3, gripper_time=0.05, publish_rate=50.0)


def run_mission(tree_name: str):
    with open(os.path.join(TREES, tree_name)) as f:
        text = f.read().replace("include: [lib/pick_place.yaml]", f"include: [{os.path.join(TREES, 'lib', 'pick_place.yaml')}]")
    with SimInThread(**SIM) as sim, RosHarness(text, tick_rate_hz=10.0) as h:
        low_at: list[float] = []
        h.peer.create_subscription(BatteryState, "battery",
                                   lambda m: low_at.append(time.time()) if m.percentage < 0.2 and not low_at else None, 10)
        h.spin_until(lambda: h.tree.tick_count > 0 and h.tree.root.status is not RUNNING, timeout=30)
        events = [what for _, what in sim.events]
        dock_at = next(t for t, what in sim.events if what.startswith("dock started"))
        return h.tree.root.status, h.tree.blackboard.data["picked"], events, dock_at - low_at[0], h.tree


def index(events, prefix, start=0):
    return next(i for i, e in enumerate(events) if i >= start and e.startswith(prefix))


def test_the_non_reactive_sequence_finishes_the_pick_before_it_notices_the_battery():
    status, picked, events, _, _ = run_mission("battery_sequence.yaml")
    assert status is SUCCESS and picked == 3
    first_dock = index(events, "dock started")
    assert index(events, "object released") < first_dock  # the first pick went on to the end
    assert not any("preempted" in e for e in events)


@pytest.mark.parametrize("tree_name", ["battery_reactive.yaml", "battery_fsm.yaml", "battery_hfsm.yaml"])
def test_reactive_trees_abandon_the_move_at_once_charge_and_go_back_to_work(tree_name):
    status, picked, events, reaction, tree = run_mission(tree_name)
    assert status is SUCCESS and picked == 3
    first_dock = index(events, "dock started")
    assert events[first_dock - 1] == "move_to_object preempted by dock" or "move_to_object preempted by dock" in events[first_dock - 2:first_dock + 1]
    assert "object grasped" not in events[:first_dock]  # nothing was picked before charging
    assert index(events, "docked, charging") < index(events, "move_to_object started", first_dock)  # back to work after charging
    # At 10 Hz periodic ticks alone would average 50 ms; the flip of the condition asks for an early tick.
    assert reaction < 0.1, f"reaction took {reaction * 1000:.1f} ms"


def test_the_state_machine_reports_its_transitions():
    _, _, _, _, tree = run_mission("battery_fsm.yaml")
    machine = tree.root
    fired = [(f.source, f.target) for f in machine.history]
    assert fired[:3] == [("starting", "nominal"), ("nominal", "charging"), ("charging", "nominal")]
    assert fired[-1] == ("nominal", "done")
    assert machine.history[1].trigger == "when robot/battery_low succeeded"


def test_the_nested_machine_is_interrupted_inside_its_inner_state_and_resumes_fresh():
    _, _, events, _, tree = run_mission("battery_hfsm.yaml")
    outer = tree.root
    inner = tree.by_path["robot[nominal]"]
    assert [(f.source, f.target) for f in outer.history][:3] == [("starting", "nominal"), ("nominal", "charging"), ("charging", "nominal")]
    assert inner.current == "finished"
    assert ("decide", "fetch") in [(f.source, f.target) for f in inner.history]
