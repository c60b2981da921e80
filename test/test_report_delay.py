"""The status report of an early tick follows it by REPORT_DELAY on a LeanExecutor.

Why: the early tick is a reaction (here: a condition flips, the action leaf cancels its
goal); publishing /diagnostics inside the same callback put its write and ~0.3 ms of CPU
right behind the cancel request, and the request reached its server 0.1-0.2 ms later
(bench_executor --only reaction --peer). The report must still come, once, with the
state after the tick; periodic ticks and other executors report inline as before.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool

from bt_ros.ros.executor import REPORT_DELAY

from ros_helpers import PatientServer, RosHarness

TREE = """
root:
  retry:
    attempts: -1
    child:
      reactive_sequence:
        name: guarded
        children:
          - condition: {name: ok, topic: estop_ok, type: std_msgs/msg/Bool, expr: "msg.data"}
          - action: {name: work, ros_action: work, type: test_msgs/action/Fibonacci, goal: {order: 1}, timeout: 60}
"""


class Setup(RosHarness):
    """The tree on ``kind`` (lean or single), a Fibonacci server, an estop_ok publisher and
    the executor's /diagnostics publishes time-stamped."""

    def __init__(self, kind: str) -> None:
        super().__init__(TREE, spin_with=kind, tick_rate_hz=1.0, executor=kind)
        self.server = PatientServer(self.peer)
        self.pub = self.peer.create_publisher(Bool, "estop_ok", 10)
        self.reports: list[tuple[int, str]] = []  # (monotonic ns, the running leaves)
        self.peer.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.published: list[tuple[int, int]] = []  # (spin, monotonic ns) of each report
        self.spins = 0
        publish = self.bt._diag_pub.publish

        def stamped(msg: object) -> None:  # the real publisher, with a time stamp
            self.published.append((self.spins, time.monotonic_ns()))
            publish(msg)

        self.bt._diag_pub.publish = stamped

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith("bt_executor"):
                running = next((kv.value for kv in status.values if kv.key == "running"), "")
                self.reports.append((time.monotonic_ns(), running))

    def spin_until(self, predicate, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not predicate():
            self.pub.publish(Bool(data=self.ok))
            self.spins += 1
            self.executor.spin_once(timeout_sec=0.01)
        assert predicate(), "condition not met in time"


def _flip(kind: str) -> tuple[Setup, list[tuple[int, int]], list[int]]:
    """Run the goal, flip estop_ok to False; returns the setup, the (spin, ns) of the leaf's
    cancel and the spins in which a report was published after it."""
    s = Setup(kind)
    s.ok = True
    s.spin_until(lambda: s.server.goals and any("work" in r for _, r in s.reports))
    leaf = s.bt.tree.by_path["retry/guarded/work"]
    cancel = leaf._cancel
    cancels: list[tuple[int, int]] = []

    def stamped(handle: object) -> None:
        cancels.append((s.spins, time.monotonic_ns()))
        cancel(handle)

    leaf._cancel = stamped
    s.ok = False
    s.spin_until(lambda: len(s.server.cancels) == 1 and s.reports and "work" not in s.reports[-1][1], 5.0)
    assert len(cancels) == 1
    return s, cancels, [spin for spin, ns in s.published if ns >= cancels[0][1]]


def test_lean_reports_an_early_tick_once_after_the_delay_with_the_state_after_it():
    s, cancels, spins = _flip("lean")
    try:
        # (It may come before REPORT_DELAY from another callback, e.g. the ~/tree timer's.)
        assert spins[0] > cancels[0][0], "the early tick's report went out inside its callback"
        assert s.bt._report_alarm is None and "work" not in s.reports[-1][1]  # the state after the halt
        count = len(spins)
        s.executor.spin_once(timeout_sec=REPORT_DELAY * 5)
        assert len([1 for _, ns in s.published if ns >= cancels[0][1]]) == count  # once, not again
    finally:
        s.close()


def test_single_still_reports_inside_the_tick():
    s, cancels, spins = _flip("single")
    try:
        assert spins and spins[0] == cancels[0][0]  # in the same callback as the cancel
    finally:
        s.close()


def test_a_pending_report_is_dropped_with_its_executor():
    s = Setup("lean")
    try:
        s.ok = True
        s.spin_until(lambda: s.server.goals)
        s.bt._tick(early=True)
        assert s.bt._report_alarm is not None
        s.executor.remove_node(s.bt)
        assert s.bt._report_alarm is None
    finally:
        s.executor.add_node(s.bt)
        s.close()


def test_a_pending_report_goes_out_before_the_next_tick():
    """Every tick's headline is reported: one still pending when the next tick starts goes
    out first (two early ticks within REPORT_DELAY must not merge into one report)."""
    s = Setup("lean")
    try:
        s.ok = True
        s.spin_until(lambda: s.server.goals and any("work" in r for _, r in s.reports))
        before = len(s.published)
        s.bt.state.running = False  # a new headline, reported later as an early tick's is
        s.bt.publish_status(later=True)
        assert s.bt._report_alarm is not None and len(s.published) == before
        s.bt._tick(early=True)
        assert len(s.published) == before + 1 and s.bt._report_alarm is None
    finally:
        s.bt.state.running = True
        s.close()
