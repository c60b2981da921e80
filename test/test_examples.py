"""The example trees patrol_guard.yaml, two_sensors.yaml and ci_pipeline.yaml, run
end to end in an in-process BtExecutor against services and publishers in the test;
and every tree in trees/ validates with the installed ``bt_ros`` command.

Each test checks the outcome and the path that led to it: the order of the service
calls, which branches were halted (recorded with ``Tree.traced``), and the final
status of every node that matters, by path.

Servers on ``h.peer`` run on the harness' single-threaded executor, so they answer
at once; the one server that must never answer lives in its own rclpy Context with
its own executor on a thread (NeverAnswers), so it cannot block the harness.
"""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from bt_ros import FAILURE, IDLE, RUNNING, SUCCESS

from conftest import REPO, TREES
from ros_helpers import RosHarness

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")


# ---------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------

def tree_text(name: str) -> str:
    with open(os.path.join(TREES, name)) as f:
        return f.read()


def finished(h: RosHarness, timeout: float) -> object:
    """Spin until the tree's run has ended; returns the root status."""
    h.spin_until(lambda: h.bt.state.runs >= 1, timeout)
    return h.tree.root.status


def spin_publishing(h: RosHarness, publish, until, timeout: float, period: float = 0.05):
    """Spin, calling ``publish()`` every ``period`` s (subscriptions match after a
    while, and wait_for only counts messages after its activation), until ``until()``."""
    end = time.monotonic() + timeout
    next_publish = 0.0
    while time.monotonic() < end:
        value = until()
        if value:
            return value
        if time.monotonic() >= next_publish:
            publish()
            next_publish = time.monotonic() + period
        h.executor.spin_once(timeout_sec=0.005)
    value = until()
    assert value, f"condition not met within {timeout} s"
    return value


def story(events: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """Events with repeats merged: consecutive identical calls become one, and a burst
    of halts (reported deepest first) becomes its last, shallowest node."""
    out: list[tuple[str, str]] = []
    for event in events:
        if out and out[-1][0] == event[0] and (event[0] == "halted" or out[-1] == event):
            out[-1] = event
        else:
            out.append(event)
    return out




# ---------------------------------------------------------------------------------
# patrol_guard.yaml: priorities in a reactive_fallback
# ---------------------------------------------------------------------------------

class Game:
    """The guard's abilities as Trigger services that answer at once, logging each call
    into ``events`` (shared with the halt recorder, so the two interleave in order)."""

    def __init__(self, node, events: list) -> None:
        self.events = events
        for name in ("patrol_step", "search", "engage"):
            node.create_service(Trigger, name, self._handler(name))

    def _handler(self, name: str):
        def handle(_request, response):
            self.events.append(("call", name))
            response.success = True
            return response
        return handle

    def calls(self, name: str) -> int:
        return self.events.count(("call", name))


def test_the_guard_patrols_searches_when_it_hears_a_noise_and_engages_the_enemy_it_sees():
    with RosHarness(tree_text("patrol_guard.yaml"), tick_rate_hz=20.0) as h:
        events: list[tuple[str, str]] = []
        game = Game(h.peer, events)
        noise = h.peer.create_publisher(Bool, "noise_heard", 10)
        enemy = h.peer.create_publisher(Bool, "enemy_visible", 10)
        with h.tree.traced(lambda node: None, lambda node: events.append(("halted", node.path))):
            # Nothing seen or heard yet: the conditions fail (no message) and it patrols.
            h.spin_until(lambda: game.calls("patrol_step") >= 2, timeout=10)
            s = h.tree.statuses()
            assert s["guard"] is RUNNING and s["guard/patrol"] is RUNNING
            assert s["guard/engage"] is FAILURE and s["guard/engage/attack"] is IDLE
            assert s["guard/search"] is FAILURE and s["guard/search/keep_searching"] is IDLE
            assert h.tree.by_path["guard/search/noise_heard"].reason == "no message on /noise_heard yet"

            # A noise: the search preempts the patrol, and keeps going while it is heard.
            spin_publishing(h, lambda: noise.publish(Bool(data=True)), lambda: game.calls("search") >= 2, timeout=5)
            patrol_steps = game.calls("patrol_step")
            s = h.tree.statuses()
            assert s["guard/search"] is RUNNING and s["guard/patrol"] is IDLE

            # An enemy: engaging preempts the search; its success ends the mission.
            spin_publishing(h, lambda: enemy.publish(Bool(data=True)), lambda: h.bt.state.runs >= 1, timeout=5)

        assert h.tree.root.status is SUCCESS
        assert game.calls("patrol_step") == patrol_steps  # no patrol step after the halt
        assert game.calls("engage") == 1
        assert story(events) == [
            ("call", "patrol_step"),
            ("halted", "guard/patrol"),
            ("call", "search"),
            ("halted", "guard/search"),
            ("call", "engage"),
        ]
        patrol_halt = [p for kind, p in events if kind == "halted" and p.startswith("guard/patrol")]
        assert patrol_halt[-2:] == ["guard/patrol/patrol_round", "guard/patrol"]
        assert patrol_halt[0] in ("guard/patrol/patrol_round/pause", "guard/patrol/patrol_round/step")
        s = h.tree.statuses()
        assert s["guard"] is SUCCESS and s["guard/engage"] is SUCCESS and s["guard/engage/attack"] is SUCCESS
        assert s["guard/search"] is IDLE and s["guard/patrol"] is IDLE


def test_the_guard_goes_back_to_its_patrol_when_the_noise_stops():
    with RosHarness(tree_text("patrol_guard.yaml"), tick_rate_hz=20.0) as h:
        events: list[tuple[str, str]] = []
        game = Game(h.peer, events)
        noise = h.peer.create_publisher(Bool, "noise_heard", 10)
        with h.tree.traced(lambda node: None, lambda node: events.append(("halted", node.path))):
            h.spin_until(lambda: game.calls("patrol_step") >= 1, timeout=10)
            spin_publishing(h, lambda: noise.publish(Bool(data=True)), lambda: game.calls("search") >= 1, timeout=5)
            steps_before = game.calls("patrol_step")
            spin_publishing(h, lambda: noise.publish(Bool(data=False)),
                            lambda: game.calls("patrol_step") > steps_before, timeout=5)

        assert h.tree.root.status is RUNNING  # a guard without enemies patrols forever
        assert story(events) == [
            ("call", "patrol_step"),
            ("halted", "guard/patrol"),
            ("call", "search"),
            # the search's own condition failed: the reactive_sequence halted its actions
            ("halted", "guard/search/keep_searching"),
            ("call", "patrol_step"),
        ]
        s = h.tree.statuses()
        assert s["guard/search"] is FAILURE and s["guard/search/keep_searching"] is IDLE
        assert h.tree.by_path["guard/search/noise_heard"].reason == "'msg.data' is false"
        assert s["guard/patrol"] is RUNNING
        assert game.calls("engage") == 0


# ---------------------------------------------------------------------------------
# two_sensors.yaml: parallel with success_threshold 2 of 3
# ---------------------------------------------------------------------------------

SENSORS = ("lidar", "camera", "sonar")


def run_sensors(report: dict[str, bool], timeout: float = 6.0):
    """Run two_sensors.yaml while the sensors in ``report`` publish that value;
    returns (root status, statuses, halted paths, 'ready' messages, seconds to finish, tree)."""
    with RosHarness(tree_text("two_sensors.yaml"), tick_rate_hz=20.0) as h:
        ready: list[str] = []
        h.peer.create_subscription(String, "ready", lambda m: ready.append(m.data), 10)
        pubs = {s: h.peer.create_publisher(Bool, f"{s}_ok", 10) for s in SENSORS}
        halted: list[str] = []

        def publish() -> None:
            for sensor, value in report.items():
                pubs[sensor].publish(Bool(data=value))

        with h.tree.traced(lambda node: None, lambda node: halted.append(node.path)):
            h.spin_until(lambda: h.tree.tick_count > 0, timeout=5)
            t0 = time.monotonic()
            spin_publishing(h, publish, lambda: h.bt.state.runs >= 1, timeout=timeout)
            elapsed = time.monotonic() - t0
        if h.tree.root.status is SUCCESS:
            h.spin_until(lambda: ready, timeout=2)
        else:
            h.spin(0.1)  # nothing may be announced
        return h.tree.root.status, h.tree.statuses(), halted, ready, elapsed, h.tree


def test_two_of_three_sensors_reporting_ok_start_the_robot_and_the_wait_for_the_third_is_halted():
    # The sonar reports, but not OK: that is no success for its wait_for.
    status, s, halted, ready, elapsed, _ = run_sensors({"lidar": True, "camera": True, "sonar": False})
    assert status is SUCCESS
    assert s["startup/sensors"] is SUCCESS
    assert s["startup/sensors/lidar"] is SUCCESS and s["startup/sensors/camera"] is SUCCESS
    assert s["startup/sensors/sonar"] is IDLE
    assert halted == ["startup/sensors/sonar"]
    assert s["startup/announce_ready"] is SUCCESS and ready == ["sensors ready"]
    assert elapsed < 0.9, f"took {elapsed:.2f} s: it should not wait for any timeout"


def test_only_one_sensor_reporting_fails_the_start_up_when_the_second_wait_times_out():
    status, s, halted, ready, elapsed, tree = run_sensors({"camera": True})
    assert status is FAILURE
    # The sonar's 1 s deadline passes first (one failure: two successes still
    # possible), the lidar's 2 s deadline makes the second.
    assert 1.9 <= elapsed < 2.8, f"failed after {elapsed:.2f} s, not at the lidar's 2 s timeout"
    assert s["startup/sensors/camera"] is SUCCESS
    assert s["startup/sensors/sonar"] is FAILURE and s["startup/sensors/lidar"] is FAILURE
    assert halted == []  # nothing was left running
    assert tree.failure() == ("startup/sensors", "2 of 3 children failed (failure_threshold 2)")
    assert tree.by_path["startup/sensors/lidar"].reason == "no message on /lidar_ok satisfied 'msg.data' within 2 s"
    assert s["startup/announce_ready"] is IDLE and ready == []


def test_two_sensors_timing_out_fail_the_start_up_at_once_without_waiting_for_the_third():
    status, s, halted, ready, elapsed, tree = run_sensors({})
    assert status is FAILURE
    # camera and sonar time out at 1 s: two successes are impossible, so the parallel
    # fails then and halts the lidar's wait instead of waiting for its 2 s.
    assert 0.9 <= elapsed < 1.7, f"failed after {elapsed:.2f} s, not at the 1 s timeouts"
    assert s["startup/sensors/camera"] is FAILURE and s["startup/sensors/sonar"] is FAILURE
    assert s["startup/sensors/lidar"] is IDLE
    assert halted == ["startup/sensors/lidar"]
    assert tree.failure() == ("startup/sensors", "2 of 3 children failed (failure_threshold 2)")
    assert tree.by_path["startup/sensors/sonar"].reason == "no message on /sonar_ok satisfied 'msg.data' within 1 s"
    assert s["startup/announce_ready"] is IDLE and ready == []


# ---------------------------------------------------------------------------------
# ci_pipeline.yaml: service calls, retry, timeout, store and log
# ---------------------------------------------------------------------------------

ARTIFACT = "app-1.4.2+g3f9c2e1.tar.gz"


class CI:
    """ci/build, ci/test and (unless ``deploy`` is False) ci/deploy on ``node``; the test
    suite fails its first ``test_failures`` runs. ``calls`` logs every call in order."""

    def __init__(self, node, test_failures: int = 0, deploy: bool = True) -> None:
        self.calls: list[str] = []
        self.test_failures = test_failures
        node.create_service(Trigger, "ci/build", self._build)
        node.create_service(Trigger, "ci/test", self._test)
        if deploy:
            node.create_service(Trigger, "ci/deploy", self._deploy)

    def _build(self, _request, response):
        self.calls.append("build")
        response.success, response.message = True, ARTIFACT
        return response

    def _test(self, _request, response):
        self.calls.append("test")
        failing = self.calls.count("test") <= self.test_failures
        response.success = not failing
        response.message = "2 tests failed: test_network_retry, test_cache_ttl" if failing else "412 passed"
        return response

    def _deploy(self, _request, response):
        self.calls.append("deploy")
        response.success, response.message = True, "deployed to staging"
        return response


class NeverAnswers:
    """ci/deploy in a node of its own rclpy Context, spun on a thread: its callback holds
    every request until ``close`` (bounded), so the harness' executor never blocks on it."""

    def __init__(self, calls: list[str]) -> None:
        self.calls = calls
        self.received: list[float] = []
        self.release = threading.Event()
        self.stop = threading.Event()
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("deploy_server", context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)
        self.node.create_service(Trigger, "ci/deploy", self._deploy, callback_group=ReentrantCallbackGroup())
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 - e.g. answering a request that was withdrawn
                pass

    def _deploy(self, _request, response):
        self.calls.append("deploy")
        self.received.append(time.monotonic())
        self.release.wait(timeout=10.0)
        response.success, response.message = True, "deployed, too late"
        return response

    def close(self) -> None:
        self.release.set()
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def __enter__(self) -> NeverAnswers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def test_a_flaky_test_suite_that_fails_twice_then_passes_is_retried_and_the_build_is_deployed(capfd):
    with RosHarness(tree_text("ci_pipeline.yaml"), tick_rate_hz=20.0) as h:
        ci = CI(h.peer, test_failures=2)
        assert finished(h, timeout=15) is SUCCESS
        assert ci.calls == ["build", "test", "test", "test", "deploy"]
        assert h.tree.blackboard.data["artifact"] == ARTIFACT  # stored from the build's response
        s = h.tree.statuses()
        for path in ("pipeline", "pipeline/build", "pipeline/report_build", "pipeline/flaky_tests",
                     "pipeline/flaky_tests/run_tests", "pipeline/deploy_deadline",
                     "pipeline/deploy_deadline/deploy", "pipeline/report_deploy"):
            assert s[path] is SUCCESS, path
        assert h.tree.by_path["pipeline/flaky_tests"].failed == 2
    log = capfd.readouterr().err
    assert f"built {ARTIFACT}" in log and f"deployed {ARTIFACT}" in log
    assert log.index(f"built {ARTIFACT}") < log.index(f"deployed {ARTIFACT}")


def test_a_test_suite_that_always_fails_fails_the_pipeline_at_the_retry_and_nothing_is_deployed():
    with RosHarness(tree_text("ci_pipeline.yaml"), tick_rate_hz=20.0) as h:
        ci = CI(h.peer, test_failures=99)
        assert finished(h, timeout=15) is FAILURE
        assert ci.calls == ["build", "test", "test", "test"]
        assert h.tree.failure() == ("pipeline/flaky_tests", "all 3 attempts failed")
        assert h.bt.state.last_result == "FAILURE at pipeline/flaky_tests: all 3 attempts failed"
        assert h.tree.by_path["pipeline/flaky_tests/run_tests"].reason == (
            "ci/test: response.success is false (2 tests failed: test_network_retry, test_cache_ttl)")
        s = h.tree.statuses()
        assert s["pipeline/build"] is SUCCESS and s["pipeline/report_build"] is SUCCESS
        assert s["pipeline/flaky_tests"] is FAILURE and s["pipeline/flaky_tests/run_tests"] is FAILURE
        assert s["pipeline/deploy_deadline"] is IDLE and s["pipeline/deploy_deadline/deploy"] is IDLE
        assert s["pipeline/report_deploy"] is IDLE


def test_a_deploy_that_never_answers_fails_the_pipeline_at_the_deadline_and_its_request_is_withdrawn():
    calls: list[str] = []
    with NeverAnswers(calls) as server, RosHarness(tree_text("ci_pipeline.yaml"), tick_rate_hz=20.0, autostart=False) as h:
        ci = CI(h.peer, test_failures=0, deploy=False)
        ci.calls = calls  # one log for the servers of both contexts
        probe = h.peer.create_client(Trigger, "ci/deploy")
        h.spin_until(probe.service_is_ready, timeout=10)  # so the deadline measures the call, not discovery
        h.start()
        assert finished(h, timeout=10) is FAILURE
        failed_at = time.monotonic()
        assert calls == ["build", "test", "deploy"]
        assert h.tree.failure() == ("pipeline/deploy_deadline", "timed out after 1.5 s")
        waited = failed_at - server.received[0]
        assert 1.3 <= waited < 2.2, f"the deploy was given {waited:.2f} s, not its 1.5 s deadline"
        s = h.tree.statuses()
        assert s["pipeline/flaky_tests"] is SUCCESS
        assert s["pipeline/deploy_deadline"] is FAILURE
        assert s["pipeline/deploy_deadline/deploy"] is IDLE  # halted by the timeout
        assert s["pipeline/report_deploy"] is IDLE
        deploy = h.tree.by_path["pipeline/deploy_deadline/deploy"]
        assert deploy.future is None  # the request was withdrawn
        # The late answer, once it comes, changes nothing.
        server.release.set()
        h.spin(0.3)
        assert h.tree.root.status is FAILURE and h.bt.state.runs == 1
        assert h.tree.statuses()["pipeline/deploy_deadline/deploy"] is IDLE


# ---------------------------------------------------------------------------------
# every tree validates
# ---------------------------------------------------------------------------------

def test_every_tree_in_trees_passes_bt_ros_validate():
    files = sorted(glob.glob(os.path.join(TREES, "**", "*.yaml"), recursive=True))
    # bad.yaml is the README's sample of error messages (test_readme.py checks its output).
    names = [os.path.relpath(f, REPO) for f in files if os.path.basename(f) != "bad.yaml"]
    for example in ("trees/patrol_guard.yaml", "trees/two_sensors.yaml", "trees/ci_pipeline.yaml"):
        assert example in names
    result = subprocess.run([BT_ROS, "validate", *names], capture_output=True, text=True, timeout=120,
                            cwd=REPO, env=os.environ.copy())
    assert result.returncode == 0, result.stdout + result.stderr
    for name in names:
        assert f"{name}: OK" in result.stdout, result.stdout
