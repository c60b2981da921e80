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


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_sim_exits_cleanly_on_a_signal_even_mid_motion(signum):
    """Shutdown used to end with "The following exception was never retrieved: cannot use
    Destroyable" (a worker-thread callback outliving the executor's guard condition)."""
    proc = subprocess.Popen([BT_ROS_SIM, "--ros-args", "-p", "motion_time:=5.0", "-p", "publish_rate:=200.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        with Peer() as peer:
            battery: list = []
            peer.node.create_subscription(BatteryState, "battery", battery.append, 10)
            peer.spin_until(lambda: battery, timeout=15)
            client = peer.node.create_client(Trigger, "move_to_object")
            peer.spin_until(client.service_is_ready, timeout=10)
            pending = client.call_async(Trigger.Request())  # a motion in progress at the signal
            peer.spin(0.3)
            proc.send_signal(signum)
            peer.spin_until(pending.done, timeout=10)
            assert not pending.result().success  # answered (preempted by the shutdown), not left hanging
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "never retrieved" not in err and "Traceback" not in err, err


def test_the_sim_help_is_a_usage_text():
    result = subprocess.run([BT_ROS_SIM, "--help"], capture_output=True, text=True, timeout=30, env=os.environ.copy())
    assert result.returncode == 0
    lines = result.stdout.splitlines()
    assert lines[0] == "usage: bt_ros_sim [--ros-args [-r __ns:=/NAMESPACE] [-p NAME:=VALUE ...]]"
    assert "``" not in result.stdout and "* " not in result.stdout  # no raw docstring markup
    assert "bt_ros_sim --ros-args -r __ns:=/robot1" in result.stdout
    assert "ros2 param list /bt_ros_sim" in result.stdout and "param describe" not in result.stdout
    for name in ("battery_drain_rate", "motion_time", "fail_grasp_every", "pregrasp_miss_every"):
        assert f"  {name} " in result.stdout
    for name in ("battery", "odom", "goal_pose", "move_to_object", "gripper/close", "check_pregrasp"):
        assert name in result.stdout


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
