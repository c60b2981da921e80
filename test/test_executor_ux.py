"""An executor that tells a new user the truth (bt_ros issue 12): it says when it waits
for /clock, a stopped robot stays stopped across reloads, repeated identical failures
do not flood the log, a tree that never ran says it waits for ~/start, a refusal names
the version still running, and a node with no tree says so on /diagnostics. Real rclpy
nodes, real subprocesses of the console script, real DDS on localhost."""
from __future__ import annotations

import json
import re
import textwrap
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bt_ros.ros.status_report import RepeatFilter, clock_text

from ros_helpers import LATCHED, ExecutorProcess, PatientServer, Peer, RosHarness

WARN, ERROR = b"\x01", b"\x02"

GOAL_TREE = """
root:
  sequence:
    name: {name}
    children:
      - action: {{name: work, ros_action: work, type: test_msgs/action/Fibonacci, goal: {{order: 2}}, timeout: 60}}
"""


def Subprocess(tmp_path, tree_path: str, *ros_args: str) -> ExecutorProcess:
    return ExecutorProcess(str(tmp_path), tree_path, *ros_args)


@pytest.fixture()
def peer():
    with Peer() as p:
        yield p


def watch_diagnostics(node, name: str = "/bt_executor") -> list:
    """Every /diagnostics status of ``name`` (subscribed from ``node``)."""
    got: list = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda msg: got.extend(s for s in msg.status if s.name == name), 50)
    return got


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


# -- 1: use_sim_time with no /clock ---------------------------------------------------------
def test_sim_time_without_clock_says_waiting_for_clock_also_when_the_clock_stops(tmp_path, peer):
    """use_sim_time:=true and no /clock: the node published nothing at all (its status
    timer ran on ROS time). Now /diagnostics says WARN "waiting for /clock" (no /clock
    yet), the tree runs while a peer publishes /clock, and when the peer stops (a paused
    simulator) it says so again; the log says it once per stall."""
    tree = tmp_path / "t.yaml"
    tree.write_text("root: {wait: {name: w, seconds: 1000}}\n")
    ex = Subprocess(tmp_path, str(tree), "-p", "use_sim_time:=true", "-p", "status_period:=0.2",
                    "-p", "tick_rate_hz:=20.0")
    try:
        diags = watch_diagnostics(peer.node)
        first = peer.spin_until(lambda: next((d for d in diags if "/clock" in d.message), None), timeout=20)
        assert first.level == WARN, first.message
        assert first.message.startswith("waiting for /clock (use_sim_time is true; no /clock received in "), first.message
        assert values(first)["ticks"] == "0" and values(first)["state"] == "running"

        clock = peer.node.create_publisher(Clock, "/clock", 10)
        sim = [100.0]

        def publish_clock() -> None:
            sim[0] += 0.02
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(sim[0]), int((sim[0] % 1) * 1e9)
            clock.publish(msg)

        timer = peer.node.create_timer(0.02, publish_clock)  # the peer's own (system) clock
        peer.spin_until(lambda: diags[-1].message == "RUNNING: w" and int(values(diags[-1])["ticks"]) > 5, timeout=10)
        assert diags[-1].level == b"\x00"

        peer.node.destroy_timer(timer)  # the simulator pauses
        stalled = peer.spin_until(
            lambda: next((d for d in reversed(diags) if "ROS time has not moved" in d.message), None), timeout=5)
        assert stalled.level == WARN
        assert re.fullmatch(r"waiting for /clock \(use_sim_time is true; ROS time has not moved for \d+ s\)",
                            stalled.message), stalled.message
        ticks = int(values(stalled)["ticks"])
        assert values(stalled)["achieved_rate_hz"] == "0.00"  # not the rate from before the pause
        peer.spin(0.6)
        assert int(values(diags[-1])["ticks"]) == ticks  # nothing ticks while ROS time stands still
        assert diags[-1].message.startswith("waiting for /clock")  # still said, every status_period
        assert ex.stop() == 0
        out = ex.output()
        assert out.count("waiting for /clock (use_sim_time is true; no /clock received in") == 1, out
        assert out.count("waiting for /clock (use_sim_time is true; ROS time has not moved for") == 1, out
        assert out.count("ROS time moves again") == 1, out
    finally:
        if ex.proc.poll() is None:
            ex.proc.kill()


# -- 2: a stopped executor stays stopped -----------------------------------------------------
def test_reload_and_new_tree_file_after_stop_stay_stopped_until_start(tmp_path):
    """~/reload (and a new tree_file) after ~/stop restarted the mission because
    autostart is true. Now the new tree is loaded but waits for ~/start: no goal is
    sent until then."""
    other = tmp_path / "other.yaml"
    other.write_text(textwrap.dedent(GOAL_TREE.format(name="other")))
    with RosHarness(GOAL_TREE.format(name="first"), tick_rate_hz=20.0,
                    allowed_tree_dirs=[str(tmp_path), "/tmp"]) as h:
        server = PatientServer(h.peer)
        diags = watch_diagnostics(h.peer)
        h.spin_until(lambda: server.goals)
        assert h.trigger("stop").success
        h.spin_until(lambda: server.cancels)

        with open(h.tree_path, "w") as f:
            f.write(textwrap.dedent(GOAL_TREE.format(name="edited")))
        response = h.trigger("reload")
        assert response.success, response.message
        h.spin_until(lambda: h.tree.root.name == "edited")
        h.spin(0.5)
        assert not h.bt.state.running and h.tree.tick_count == 0 and len(server.goals) == 1
        h.spin_until(lambda: diags and diags[-1].message == "stopped by ~/stop")
        assert diags[-1].level == WARN and values(diags[-1])["tree_file"] == h.tree_path

        assert h.bt.set_parameters([Parameter("tree_file", value=str(other))])[0].successful
        h.spin_until(lambda: h.tree.root.name == "other")
        h.spin(0.5)
        assert not h.bt.state.running and h.tree.tick_count == 0 and len(server.goals) == 1

        assert h.trigger("start").success  # only ~/start moves the robot again
        h.spin_until(lambda: len(server.goals) == 2)
        assert h.bt.state.running and h.tree.root.name == "other"

        # A reload while running still swaps the tree in and runs it (autostart).
        assert h.trigger("reload").success
        h.spin_until(lambda: len(server.goals) == 3, timeout=5)
        assert h.bt.state.running


# -- 3: repeated identical failures ------------------------------------------------------------
def test_restart_with_a_tree_that_fails_at_once_logs_one_line_per_10_s_with_the_count(tmp_path, peer):
    """on_finish:=restart with a tree that fails at once logged an ERROR per run (104
    lines in 40 s at 10 Hz, 20 per second here). Now the first, then one per 10 s that
    says how many came, and ~/stop says how many were held back since: every run is
    accounted for."""
    tree = tmp_path / "fails.yaml"
    tree.write_text("blackboard: {ok: false}\nroot: {check: {name: gate, expr: ok}}\n")
    ex = Subprocess(tmp_path, str(tree), "-p", "on_finish:=restart", "-p", "tick_rate_hz:=20.0",
                    "-p", "status_period:=0.2")
    line = "tree finished: FAILURE at gate: 'ok' is false"
    try:
        diags = watch_diagnostics(peer.node)
        peer.spin_until(lambda: line in ex.output(), timeout=20)
        first_seen = time.monotonic()
        peer.spin_until(lambda: "(again " in ex.output(), timeout=14)
        again_after = time.monotonic() - first_seen
        assert 9.0 <= again_after <= 11.5, again_after
        peer.spin(0.5)
        assert peer.call(Trigger, "/bt_executor/stop").success
        peer.spin_until(lambda: diags and diags[-1].message == "stopped by ~/stop", timeout=5)
        runs = int(values(diags[-1])["runs"])
        peer.spin(0.3)
        out = ex.output()
        lines = [x for x in out.splitlines() if "tree finished" in x]
        assert len(lines) == 3, lines  # was one per run: ~230 here
        assert lines[0].endswith(line)
        counts = [re.search(r"\(again (\d+) times? in the last ([\d.]+) s\)$", x) for x in lines[1:]]
        assert all(counts), lines
        assert counts[0].group(2) == "10"
        assert 150 <= int(counts[0].group(1)) <= 210, lines[1]  # 20 Hz for 10 s
        assert 1 + sum(int(c.group(1)) for c in counts) == runs, (lines, runs)  # every run is counted
        assert runs >= 180
        assert ex.stop() == 0
    finally:
        if ex.proc.poll() is None:
            ex.proc.kill()


def test_repeat_filter_holds_identical_lines_and_counts_them():
    """The rule behind the test above, on an injected clock."""
    f = RepeatFilter(interval=10.0)
    assert f.offer("error", "boom", 0.0) == [("error", "boom")]
    assert all(f.offer("error", "boom", t / 10) == [] for t in range(1, 100))  # 99 repeats in 9.9 s
    assert f.offer("error", "boom", 10.0) == [("error", "boom (again 100 times in the last 10 s)")]
    assert f.offer("error", "boom", 11.0) == []
    assert f.flush(15.0) == []  # not yet 10 s since the last line
    assert f.flush(20.5) == [("error", "boom (again 1 time in the last 10 s)")]
    assert f.flush(40.0) == []  # nothing held back
    assert f.offer("error", "boom", 45.0) == [("error", "boom (again 1 time in the last 24 s)")]
    assert f.offer("error", "boom", 46.0) == []
    # A different line: what was held back is said first, then the new line, at once.
    assert f.offer("info", "ok", 47.5) == [("error", "boom (again 1 time in the last 2.5 s)"), ("info", "ok")]
    assert f.reset(43.0) == [] and f.offer("info", "ok", 43.1) == [("info", "ok")]  # after a reset it is new


# -- 4: a tree that never ran ------------------------------------------------------------------
def test_autostart_false_says_waiting_for_start_and_after_stop_says_stopped_by_stop():
    """With autostart:=false a tree that never ran said WARN "stopped", like after ~/stop."""
    with RosHarness("root: {wait: {name: w, seconds: 100}}\n", autostart=False, status_period=0.2) as h:
        diags = watch_diagnostics(h.peer)
        h.spin_until(lambda: diags, timeout=5)
        assert (diags[-1].level, diags[-1].message) == (WARN, "waiting for ~/start")
        h.start()
        h.spin_until(lambda: diags[-1].message == "RUNNING: w")
        assert h.trigger("stop").success
        h.spin_until(lambda: diags[-1].message == "stopped by ~/stop")
        assert diags[-1].level == WARN


# -- 5: a refusal names the version still running ------------------------------------------------
def test_refused_reload_of_the_same_file_names_the_version_still_running(tmp_path, peer):
    """A refused reload of the same file logged "still running FILE", naming the file it
    had just refused. Now it names the running version by its load time, which
    /diagnostics also shows (loaded_at)."""
    tree = tmp_path / "pick.yaml"
    tree.write_text("root: {wait: {name: good, seconds: 1000}}\n")
    started = time.time()
    ex = Subprocess(tmp_path, str(tree), "-p", "status_period:=0.2")
    try:
        diags = watch_diagnostics(peer.node)
        peer.spin_until(lambda: diags and diags[-1].message == "RUNNING: good", timeout=20)
        loaded_at = values(diags[-1])["loaded_at"]
        assert re.fullmatch(r"\d\d:\d\d:\d\d", loaded_at), loaded_at
        seconds = range(int(started), int(time.time()) + 1)  # a slow start may take seconds
        assert loaded_at in {clock_text(float(t)) for t in seconds}, (loaded_at, started)
        time.sleep(1.1)  # the refusal comes in a later second than the load
        tree.write_text("root: {wiat: {name: bad, seconds: 1000}}\n")
        assert peer.call(Trigger, "/bt_executor/reload").success
        peer.spin_until(lambda: "refused" in diags[-1].message, timeout=5)
        assert diags[-1].message.startswith("RUNNING: good")
        peer.spin(0.3)
        out = ex.output()
        assert f"refused the new tree from {tree}; still running {tree} loaded at {loaded_at}" in out, out
        assert ex.stop() == 0
    finally:
        if ex.proc.poll() is None:
            ex.proc.kill()


# -- 6: no tree at start-up --------------------------------------------------------------------
def test_bad_startup_tree_file_says_no_tree_on_diagnostics_until_tree_file_is_set(tmp_path):
    """A bad tree_file at start-up was logged, and /diagnostics carried only the bare
    refusal. Now: ERROR "no tree: FILE refused: ...; set tree_file to load one"."""
    good = tmp_path / "good.yaml"
    good.write_text("root: {wait: {name: later, seconds: 100}}\n")
    with RosHarness("root: {wiat: 1}\n", status_period=0.2, allowed_tree_dirs=[str(tmp_path), "/tmp"]) as h:
        diags = watch_diagnostics(h.peer)
        h.spin_until(lambda: diags, timeout=5)
        assert h.tree is None and diags[-1].level == ERROR
        message = diags[-1].message
        assert message.startswith(f"no tree: {h.tree_path} refused: 1 error(s): {h.tree_path}:1:8: "), message
        assert "unknown node kind 'wiat' (did you mean 'wait'?)" in message
        assert message.endswith("; set tree_file to load one"), message
        docs: list = []
        h.peer.create_subscription(String, "/bt_executor/tree", lambda m: docs.append(json.loads(m.data)), LATCHED)
        h.spin_until(lambda: docs, timeout=5)
        assert docs[-1]["refused_file"] == h.tree_path and docs[-1]["loaded_at"] is None  # for tools
        assert not h.trigger("start").success
        assert h.bt.set_parameters([Parameter("tree_file", value=str(good))])[0].successful
        h.spin_until(lambda: diags[-1].message == "RUNNING: later")
        h.spin_until(lambda: docs[-1]["tree_file"] == str(good) and docs[-1]["loaded_at"], timeout=5)
        assert abs(docs[-1]["loaded_at"] - time.time()) < 10 and docs[-1]["refused_file"] == ""



def test_a_refusal_while_stopped_says_it_keeps_the_tree_not_that_it_still_runs(tmp_path, capfd):
    """A stopped (or inactive lifecycle) node is not running its tree: the refusal says "keeping"."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("root: {wiat: {seconds: 1}}\n")
    with RosHarness("root: {wait: {name: good, seconds: 1000}}\n", autostart=False) as h:
        assert not h.bt.state.running
        h.bt.set_parameters([Parameter("tree_file", value=str(bad))])
        h.spin_until(lambda: h.bt.state.refused, timeout=10)
        h.spin(0.2)
    err = capfd.readouterr().err
    assert f"refused the new tree from {bad}; keeping " in err, err
    assert "still running" not in err
