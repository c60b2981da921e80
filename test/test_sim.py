"""bt_ros_sim, the simulated robot, as a process: its topics, services and faults."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ros_helpers import Peer, SimInThread

BT_ROS_SIM = shutil.which("bt_ros_sim") or os.path.join(os.path.dirname(sys.executable), "bt_ros_sim")


def test_the_sim_process_publishes_its_state_and_exits_zero_on_sigint():
    proc = subprocess.Popen([BT_ROS_SIM, "--ros-args", "-p", "motion_time:=0.3", "-p", "battery_initial:=0.8"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    try:
        with Peer() as peer:
            battery, odom, seen = [], [], []
            peer.node.create_subscription(BatteryState, "battery", battery.append, 10)
            peer.node.create_subscription(Odometry, "odom", odom.append, 10)
            peer.node.create_subscription(Bool, "object_detected", seen.append, 10)
            peer.spin_until(lambda: battery and odom and seen, timeout=15)
            assert abs(battery[-1].percentage - 0.8) < 0.01
            response = peer.call(Trigger, "move_to_object", timeout=15)
            assert response.success and response.message == "at the object"
            peer.spin_until(lambda: seen[-1].data, timeout=5)
            assert battery[-1].percentage < 0.8  # moving drains the battery
            assert abs(odom[-1].pose.pose.position.x - 3.0) < 0.05
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0


@pytest.fixture()
def sim_and_peer():
    with SimInThread(motion_time=0.2, gripper_time=0.01, fail_grasp_every=2, pregrasp_miss_every=2,
                     battery_charge_rate=5.0, battery_initial=0.5) as sim, Peer() as peer:
        yield sim, peer


def test_faults_happen_when_asked_for(sim_and_peer):
    sim, peer = sim_and_peer
    assert peer.call(Trigger, "move_to_object").success
    assert peer.call(Trigger, "check_pregrasp").success  # approach 1 is good
    assert peer.call(Trigger, "gripper/close").success  # grasp 1 holds
    assert peer.call(Trigger, "move_to_object").success
    response = peer.call(Trigger, "check_pregrasp")  # approach 2 stops short
    assert not response.success and response.message == "not in the pre-grasp pose"
    assert peer.call(Trigger, "move_to_object").success
    response = peer.call(Trigger, "gripper/close")  # grasp 2 slips
    assert not response.success and response.message == "grasp failed: object slipped"
    events = [e for _, e in sim.events]
    assert "grasp slipped" in events and "object grasped" in events


def test_docking_charges_the_battery_and_a_new_motion_preempts_the_old_one(sim_and_peer):
    sim, peer = sim_and_peer
    battery: list = []
    peer.node.create_subscription(BatteryState, "battery", battery.append, 10)
    assert peer.call(Trigger, "dock").success
    peer.spin_until(lambda: battery and battery[-1].percentage > 0.95, timeout=5)
    assert battery[-1].power_supply_status == BatteryState.POWER_SUPPLY_STATUS_CHARGING
    client = peer.node.create_client(Trigger, "move_home")
    peer.spin_until(client.service_is_ready)
    first = client.call_async(Trigger.Request())
    peer.spin(0.05)
    assert peer.call(Trigger, "move_to_object").success
    peer.spin_until(first.done, timeout=5)
    assert not first.result().success and first.result().message == "preempted"
    assert "move_home preempted by move_to_object" in [e for _, e in sim.events]


def test_a_goal_pose_drives_the_robot_there(sim_and_peer):
    sim, peer = sim_and_peer
    odom: list = []
    peer.node.create_subscription(Odometry, "odom", odom.append, 10)
    pub = peer.node.create_publisher(PoseStamped, "goal_pose", 10)
    goal = PoseStamped()
    goal.pose.position.x, goal.pose.position.y = 1.5, -2.0
    peer.spin_until(lambda: pub.get_subscription_count() > 0, timeout=5)
    pub.publish(goal)
    peer.spin_until(lambda: odom and abs(odom[-1].pose.pose.position.x - 1.5) < 0.05
                    and abs(odom[-1].pose.pose.position.y + 2.0) < 0.05, timeout=5)
