"""Issue 8: a server process killed with SIGKILL while a goal or request is in flight.

Nothing tells a client that a process died: the ROS graph (and so
``server_is_ready()``, ``service_is_ready()``, ``count_publishers`` and the node
list, all measured) drops the dead server only when its DDS participant's lease
runs out, which the *server's* process announces: 20 s with Fast DDS defaults. The
leaves check the graph every 0.5 s while in flight, so they fail about half a
second after the graph learns it. The servers here are real rclpy processes that
inherit this process' whole environment; the short-lease ones get a Fast DDS XML
profile on top (lease 2 s, announced every 0.5 s, transports on loopback only).
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

from bt_ros.status import FAILURE

from ros_helpers import RosHarness

SERVER = r"""
import sys, time
import rclpy
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from std_srvs.srv import Trigger
from test_msgs.action import Fibonacci

rclpy.init()
node = rclpy.create_node("doomed_server")
group = ReentrantCallbackGroup()


def execute(handle):
    print("GOAL", flush=True)
    time.sleep(60)  # killed long before
    handle.succeed()
    return Fibonacci.Result()


def answer(request, response):
    print("REQUEST", flush=True)
    time.sleep(60)  # killed long before
    return response


if sys.argv[1] == "action":
    server = ActionServer(node, Fibonacci, "doomed", execute_callback=execute, callback_group=group)
else:
    server = node.create_service(Trigger, "doomed", answer, callback_group=group)
executor = MultiThreadedExecutor(num_threads=3)
executor.add_node(node)
print("READY", flush=True)
end = time.monotonic() + 90  # stops by itself if the test forgets it
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.1)
"""

SHORT_LEASE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="short_lease" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>loopback_udp</transport_id>
        <transport_id>shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>2</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


class DoomedServer:
    """A server process (``action`` or ``service`` on /doomed) that the test kills."""

    def __init__(self, kind: str, profile: str | None = None) -> None:
        env = os.environ.copy()
        if profile is not None:
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
        self.proc = subprocess.Popen([sys.executable, "-c", SERVER, kind], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, env=env, text=True, cwd="/tmp")
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.lines.append(line.strip())

    def kill(self) -> float:
        self.proc.kill()  # SIGKILL: no goodbye to the graph
        return time.monotonic()

    def __enter__(self) -> DoomedServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.kill()
        self.proc.wait(timeout=5)
        self._reader.join(timeout=2)


def _delay_to_failure(h: RosHarness, server: DoomedServer, started: str, timeout: float) -> tuple[float, str]:
    h.spin_until(lambda: started in server.lines, 20.0)
    h.spin(0.3)
    killed = server.kill()
    h.spin_until(lambda: h.bt.state.runs >= 1, timeout)
    assert h.tree.root.status is FAILURE
    return time.monotonic() - killed, h.tree.failure()[1]


ACTION_TREE = ("root: {action: {name: go, ros_action: doomed, type: test_msgs/action/Fibonacci, goal: {order: 3},"
               " wait_timeout: 20, timeout: 120}}")
SERVICE_TREE = "root: {action: {name: call, service: doomed, type: std_srvs/srv/Trigger, wait_timeout: 20, timeout: 120}}"


def test_dead_server_sigkilled_action_server_with_a_short_lease_fails_the_goal_within_the_lease(tmp_path):
    profile = tmp_path / "short_lease.xml"
    profile.write_text(SHORT_LEASE)
    with DoomedServer("action", str(profile)) as server, RosHarness(ACTION_TREE, tick_rate_hz=20.0) as h:
        delay, why = _delay_to_failure(h, server, "GOAL", 15.0)
        print(f"SIGKILL to FAILURE, action server with a 2 s lease: {delay:.2f} s")
        assert "action server /doomed is gone from the ROS graph while goal " in why and "was active" in why
        assert 1.0 < delay < 4.5


def test_dead_server_sigkilled_service_server_with_a_short_lease_fails_the_call_within_the_lease(tmp_path):
    profile = tmp_path / "short_lease.xml"
    profile.write_text(SHORT_LEASE)
    with DoomedServer("service", str(profile)) as server, RosHarness(SERVICE_TREE, tick_rate_hz=20.0) as h:
        delay, why = _delay_to_failure(h, server, "REQUEST", 15.0)
        print(f"SIGKILL to FAILURE, service server with a 2 s lease: {delay:.2f} s")
        assert "service /doomed is gone from the ROS graph while a request was in flight" in why
        assert 1.0 < delay < 4.5


def test_dead_server_sigkilled_action_server_with_default_settings_is_seen_only_at_the_20_s_lease():
    with DoomedServer("action") as server, RosHarness(ACTION_TREE, tick_rate_hz=20.0) as h:
        delay, why = _delay_to_failure(h, server, "GOAL", 30.0)
        print(f"SIGKILL to FAILURE, action server with Fast DDS defaults: {delay:.2f} s")
        assert "action server /doomed is gone from the ROS graph while goal " in why
        assert 15.0 < delay < 25.0
