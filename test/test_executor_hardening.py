"""An executor that cannot be killed or frozen (bt_ros issue 8): hostile reloads, what
escapes a tick, tick-rate runaway, the start-up race, bad start-up parameters and
strict JSON. Real rclpy nodes, real action servers, real subprocesses."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bt_ros import RUNNING

from ros_helpers import BT_EXECUTOR, GOAL_TREE, LATCHED, ExecutorProcess, PatientServer, Peer, RosHarness


def big_machine(states: int = 10_000) -> str:
    """A state machine of ``states`` states whose one transition names no state: a
    long load that ends in a refusal."""
    lines = ["root:", "  state_machine:", "    name: big", "    states:"]
    lines += [f"      s{i}: {{wait: {{name: w{i}, seconds: 0.01}}}}" for i in range(states)]
    lines += ["    transitions:", f"      - {{from: s{states - 1}, to: nowhere, on: SUCCESS}}"]
    return "\n".join(lines) + "\n"


class Subprocess(ExecutorProcess):
    """The executor subprocess, stopped with SIGTERM by default; stop() also says how long it took."""

    def __init__(self, tmp_path, tree_path: str, *ros_args: str) -> None:
        super().__init__(str(tmp_path), tree_path, *ros_args)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> tuple[int, float]:  # type: ignore[override]
        return super().stop(sig, timeout), self.stop_seconds


@pytest.fixture()
def peer():
    with Peer() as p:
        yield p


def watch_diagnostics(peer: Peer, name: str = "/bt_executor") -> list:
    """(receipt time, status) of every /diagnostics status of ``name``."""
    got: list = []
    peer.node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda msg: got.extend((time.monotonic(), s) for s in msg.status if s.name == name), 50)
    return got


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def set_tree_file(peer: Peer, value: str):
    request = SetParameters.Request()
    request.parameters = [ParameterMsg(name="tree_file", value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=value))]
    return peer.call(SetParameters, "/bt_executor/set_parameters", request, timeout=5).results[0]


# -- items 1 and 6: hostile reloads neither freeze nor orphan -----------------------------
def _hostile(tmp_path, case: str) -> tuple[str, tuple[str, ...]]:
    if case == "fifo_include":
        os.mkfifo(tmp_path / "never_written.yaml")
        (tmp_path / "includes_fifo.yaml").write_text("include: [never_written.yaml]\nroot: {wait: 100}\n")
        return str(tmp_path / "includes_fifo.yaml"), ()
    if case == "dev_zero":  # allowed_tree_dirs ['/']: refused as a device, not for its place
        return "/dev/zero", ("-p", "allowed_tree_dirs:=['/']")
    (tmp_path / "big.yaml").write_text(big_machine())
    return str(tmp_path / "big.yaml"), ()


@pytest.mark.parametrize("case", ["fifo_include", "dev_zero", "big_machine"])
def test_hardening_hostile_reload_keeps_ticking_and_sigterm_cancels_the_goal(tmp_path, peer, case):
    """Items 1/6: setting tree_file to a tree including a FIFO, to /dev/zero or to a
    10,000-state machine while a goal runs: the reply comes at once, the old tree keeps
    ticking (diagnostics keep coming, tick count grows), SIGTERM exits 0 within seconds
    and the goal is cancelled at the server, not orphaned."""
    goal = tmp_path / "goal.yaml"
    goal.write_text(textwrap.dedent(GOAL_TREE))
    target, extra = _hostile(tmp_path, case)
    ex = Subprocess(tmp_path, str(goal), "-p", "tick_rate_hz:=20.0", "-p", "status_period:=0.2", *extra)
    try:
        server = PatientServer(peer.node)
        diags = watch_diagnostics(peer)
        peer.spin_until(lambda: server.goals and diags, timeout=20)
        before = int(values(diags[-1][1])["ticks"])
        asked = time.monotonic()
        result = set_tree_file(peer, target)
        answered = time.monotonic() - asked
        assert answered < 3.0, answered
        if case == "dev_zero":
            assert not result.successful and "a character device, not a regular file" in result.reason
        else:
            assert result.successful, result.reason  # loading in the background
        window_start = time.monotonic()
        peer.spin(2.5)
        window = [(t, s) for t, s in diags if t >= window_start]
        after = int(values(diags[-1][1])["ticks"])
        assert after - before >= 25, (before, after, ex.output()[-2000:])  # 20 Hz: ~50 nominal
        gaps = [b[0] - a[0] for a, b in zip(window, window[1:])]
        assert window and max(gaps, default=0.0) < 1.0, gaps  # status every 0.2 s: not frozen
        assert server.cancels == []  # the old tree still runs its goal
        assert diags[-1][1].message.startswith("RUNNING: old/work")
        rc, took = ex.stop(signal.SIGTERM)
        assert rc == 0 and took < 5.0, (rc, took, ex.output()[-2000:])
        peer.spin_until(lambda: server.cancels, timeout=5)
        assert server.cancels == [bytes(server.goals[0].goal_id.uuid)]
    finally:
        if ex.proc.poll() is None:
            ex.stop(signal.SIGKILL)


def test_hardening_refused_reload_is_reported_and_tree_file_put_back(tmp_path):
    """Item 1: a tree that fails to load in the background: errors logged, /diagnostics
    says refused, tree_file goes back to the running file, and no second load starts."""
    (tmp_path / "big.yaml").write_text(big_machine(2_000))
    with RosHarness(GOAL_TREE, tick_rate_hz=20.0, allowed_tree_dirs=[str(tmp_path), "/tmp"]) as h:
        server = PatientServer(h.peer)
        h.spin_until(lambda: server.goals)
        assert h.bt.set_parameters([Parameter("tree_file", value=str(tmp_path / "big.yaml"))])[0].successful
        assert h.bt.state.loading == str(tmp_path / "big.yaml")
        ticks = h.tree.tick_count
        h.spin_until(lambda: h.bt.state.refused, timeout=15)
        assert "unknown state 'nowhere'" in h.bt.state.refused
        assert len(h.bt.state.refused) < 2000  # one line, not the list of 2000 state names
        assert h.tree.tick_count > ticks and h.tree.root.status is RUNNING
        assert h.bt.get_parameter("tree_file").value == h.tree_path
        assert h.bt.slot.loading is None and h.bt.state.loading == ""
        assert server.cancels == []


def test_hardening_a_newer_reload_supersedes_one_in_flight(tmp_path):
    """Item 1: two loads one after the other: only the newer one is swapped in."""
    (tmp_path / "slow.yaml").write_text(big_machine(3_000).replace("to: nowhere", "to: s0"))
    (tmp_path / "fast.yaml").write_text("root: {wait: {name: fast, seconds: 100}}\n")
    with RosHarness("root: {wait: {name: first, seconds: 100}}\n", tick_rate_hz=20.0,
                    allowed_tree_dirs=[str(tmp_path), "/tmp"]) as h:
        h.spin_until(lambda: h.tree.tick_count > 0)
        assert h.bt.set_parameters([Parameter("tree_file", value=str(tmp_path / "slow.yaml"))])[0].successful
        assert h.bt.set_parameters([Parameter("tree_file", value=str(tmp_path / "fast.yaml"))])[0].successful
        h.spin_until(lambda: h.tree.root.name == "fast" and h.tree.tick_count > 0, timeout=10)
        h.spin(3.0)  # the slow load finishes meanwhile: it must not replace the newer tree
        assert h.tree.root.name == "fast" and h.bt.state.tree_file == str(tmp_path / "fast.yaml")


def test_hardening_allowed_tree_dirs_refuse_files_elsewhere(tmp_path):
    """Item 6: allowed_tree_dirs limits what set_parameters may load, and is read-only."""
    inside, outside = tmp_path / "in", tmp_path / "out"
    inside.mkdir()
    outside.mkdir()
    (outside / "t.yaml").write_text("root: {wait: 100}\n")
    (inside / "t.yaml").write_text("root: {wait: {name: inside, seconds: 100}}\n")
    os.symlink(outside / "t.yaml", inside / "link.yaml")  # a link out counts as outside
    with RosHarness("root: {wait: {name: first, seconds: 100}}\n", allowed_tree_dirs=[str(inside), "/tmp"]) as h:
        # the harness tree sits in /tmp; make the rule bite by narrowing to inside/ only
        pass
    with RosHarness("root: {wait: {name: first, seconds: 100}}\n", allowed_tree_dirs=[str(inside)]) as h:
        assert h.tree is None and "outside allowed_tree_dirs" in h.bt.state.refused  # the start-up file too
        for path in (outside / "t.yaml", inside / "link.yaml"):
            result = h.bt.set_parameters([Parameter("tree_file", value=str(path))])[0]
            assert not result.successful and "outside allowed_tree_dirs" in result.reason
        assert h.bt.set_parameters([Parameter("tree_file", value=str(inside / "t.yaml"))])[0].successful
        h.spin_until(lambda: h.tree is not None and h.tree.root.name == "inside")
        result = h.bt.set_parameters([Parameter("allowed_tree_dirs", value=["/"])])[0]
        assert not result.successful  # read-only: nobody on the domain can widen it


def test_hardening_default_allowed_dirs_are_the_start_file_dir_and_package_shares(tmp_path):
    from bt_ros.ros.tree_slot import default_allowed_dirs, share_roots
    start = tmp_path / "t.yaml"
    dirs = default_allowed_dirs(str(start))
    assert dirs[0] == os.path.realpath(tmp_path)
    assert set(share_roots()) <= set(dirs) and os.path.realpath(os.path.join(sys.prefix, "share")) in dirs


# -- item 2: nothing escapes a tick ---------------------------------------------------
def _tree_docs(h: RosHarness) -> list:
    docs: list = []
    h.peer.create_subscription(String, "/bt_executor/tree", lambda m: docs.append(m.data), LATCHED)
    return docs


def test_hardening_lone_surrogate_on_the_blackboard_does_not_kill_the_node():
    """Item 2: a lone surrogate reaching the blackboard (here written from Python, as a
    plugin could) used to raise UnicodeEncodeError publishing ~/tree."""
    with RosHarness("blackboard: {s: ok}\nroot: {wait: {name: w, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        docs = _tree_docs(h)
        h.spin_until(lambda: docs and h.tree.tick_count > 0)
        h.tree.blackboard.data["s"] = "bad \ud800 text"
        h.tree.blackboard.revision += 1
        ticks = h.tree.tick_count
        h.spin_until(lambda: any("bad " in d for d in docs), timeout=5)
        doc = json.loads([d for d in docs if "bad " in d][-1])
        assert doc["blackboard"]["s"].startswith("bad ")
        h.spin(0.3)
        assert h.tree.tick_count > ticks and h.bt.state.error == ""


def test_hardening_log_of_a_lone_surrogate_does_not_kill_the_node():
    """Item 2: the tree's logger makes text encodable (rclpy raised TypeError)."""
    from bt_ros.ros.executor import SafeLogger
    with RosHarness("root: {wait: {name: w, seconds: 100}}\n") as h:
        logger = h.tree.ctx.logger
        assert isinstance(logger, SafeLogger)
        for level in ("debug", "info", "warning", "error"):
            getattr(logger, level)("lone \ud800 surrogate")  # raised TypeError before


def test_hardening_a_tick_that_raises_halts_the_tree_reports_error_and_the_node_lives():
    """Item 2: an exception from a (plugin) node: the goal is cancelled, /diagnostics
    says ERROR naming the exception, ticking stops, and ~/start runs the tree again."""
    tree = """
        root:
          parallel:
            name: both
            children:
              - action: {name: work, ros_action: work, type: test_msgs/action/Fibonacci, goal: {order: 2}, timeout: 60}
              - wait: {name: boom, seconds: 100}
    """
    with RosHarness(tree, tick_rate_hz=20.0) as h:
        server = PatientServer(h.peer)
        diags: list = []
        h.peer.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(m.status), 50)
        h.spin_until(lambda: server.goals)
        boom = h.tree.by_path["both/boom"]

        def explode():
            raise ZeroDivisionError("plugin bug")
        boom.tick = explode  # what a plugin node with a bug does
        h.spin_until(lambda: h.bt.state.error, timeout=3)
        assert "ZeroDivisionError: plugin bug" in h.bt.state.error
        assert not h.bt.state.running and h.tree.root.status is not RUNNING
        h.spin_until(lambda: server.cancels, timeout=3)  # halted: the goal is cancelled
        h.spin_until(lambda: diags and diags[-1].message.startswith("ERROR: tick raised ZeroDivisionError"), timeout=3)
        assert diags[-1].level == b"\x02" and "plugin bug" in values(diags[-1])["error"]
        ticks = h.tree.tick_count
        h.spin(0.3)
        assert h.tree.tick_count == ticks  # that run is over
        del boom.tick
        h.start()
        h.spin_until(lambda: len(server.goals) == 2, timeout=5)
        assert h.bt.state.error == "" and h.tree.root.status is RUNNING


def test_hardening_a_root_that_returns_no_status_is_an_error():
    """Item 2: a tick returning None was reported as SUCCESS."""
    with RosHarness("root: {wait: {name: w, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        h.spin_until(lambda: h.tree.tick_count > 0)
        h.tree.root.tick = lambda: None
        h.spin_until(lambda: h.bt.state.error, timeout=3)
        assert "TypeError: the root returned None instead of a status" in h.bt.state.error
        assert h.bt.state.last_result.startswith("ERROR") and "SUCCESS" not in h.bt.state.last_result


def test_hardening_shutdown_halt_runs_on_every_exit_of_main(tmp_path, peer):
    """Item 2: main() halts the tree (cancelling the goal) even when its spin raises."""
    goal = tmp_path / "goal.yaml"
    goal.write_text(textwrap.dedent(GOAL_TREE))
    script = textwrap.dedent(f"""
        import sys, time
        import bt_ros.ros.executor as ex
        def spin_then_fail(executor, stop, **kwargs):
            end = time.monotonic() + 30
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
                node = next(iter(executor.get_nodes()))
                work = node.tree.by_path.get("old/work") if node.tree else None
                if work is not None and getattr(work.state, "value", None) == "running":
                    break
            raise RuntimeError("the spin died")
        ex.spin_until_stopped = spin_then_fail
        sys.exit(ex.main(["bt_executor", "--ros-args", "-p", "tree_file:={goal}"]))
    """)
    server = PatientServer(peer.node)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=os.environ.copy(), text=True)
    try:
        peer.spin_until(lambda: server.goals or proc.poll() is not None, timeout=20)
        assert server.goals, proc.communicate(timeout=10)[0]
        peer.spin_until(lambda: server.cancels or proc.poll() is not None, timeout=10)
        peer.spin_until(lambda: server.cancels, timeout=3)
        out = proc.communicate(timeout=10)[0]
        assert proc.returncode != 0 and "the spin died" in out
        assert server.cancels == [bytes(server.goals[0].goal_id.uuid)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


# -- item 3: tick-rate runaway -------------------------------------------------------
RUNAWAY = """
root:
  repeat:
    count: -1
    child:
      force_success:
        child:
          parallel:
            success_threshold: -1
            children:
              - condition: {topic: never_published, type: std_msgs/msg/String, expr: "msg.data == 'x'"}
              - wait_for: {topic: never_published, type: std_msgs/msg/String, expr: "msg.data == 'x'", timeout: 0.5}
"""


def test_hardening_runaway_tick_rate_stays_at_the_tick_rate():
    """Item 3: this tree ticked 106/s after 10 s and 272/s after 60 s at 10 Hz: every
    tick restarted the wait_for, whose deadline (left behind when it was halted)
    brought another tick that restarted it again. Over 5 s it must stay near 10/s."""
    with RosHarness(RUNAWAY, tick_rate_hz=10.0, startup_timeout=0.0) as h:
        h.spin_until(lambda: h.tree.tick_count > 0, timeout=5)
        h.spin(1.0)
        start_ticks, start = h.tree.tick_count, time.monotonic()
        h.spin(5.0)
        rate = (h.tree.tick_count - start_ticks) / (time.monotonic() - start)
        assert rate <= 25.0, rate
        assert rate >= 5.0, rate  # still ticking
        assert h.bt.scheduler.deadline_count <= 2


# -- item 4: start-up race ---------------------------------------------------------------
def test_hardening_startup_condition_waits_for_discovery_50_launches():
    """Item 4: a root condition on a topic a peer publishes at 10 Hz failed ("no message
    yet") in 13 of 20 launches; with the start-up wait, 50 launches give 0 failures."""
    talker = Peer("talker")
    pub = talker.node.create_publisher(String, "race_chatter", 10)
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            pub.publish(String(data="hi"))
            stop.wait(0.1)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    results = []
    try:
        for _ in range(50):
            with RosHarness("root: {condition: {name: up, topic: race_chatter, type: std_msgs/msg/String, "
                            "expr: \"msg.data == 'hi'\"}}\n") as h:
                h.spin_until(lambda: h.bt.state.last_result, timeout=8)
                results.append(h.bt.state.last_result)
    finally:
        stop.set()
        thread.join(timeout=2)
        talker.close()
    assert results.count("SUCCESS") == 50, [r for r in results if r != "SUCCESS"]


def test_hardening_startup_wait_gives_up_after_startup_timeout_and_says_why():
    """Item 4: with no publisher the tree starts after startup_timeout and fails with
    the usual reason; meanwhile /diagnostics said (WARN) what it waited for."""
    with RosHarness("root: {condition: {name: up, topic: nobody_talks, type: std_msgs/msg/String, expr: 'true'}}\n",
                    startup_timeout=1.0, tick_rate_hz=20.0) as h:
        diags: list = []
        h.peer.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(m.status), 50)
        started = time.monotonic()
        h.spin_until(lambda: h.bt.state.last_result, timeout=5)
        waited = time.monotonic() - started
        assert 0.8 <= waited < 2.5, waited
        assert h.bt.state.last_result == "FAILURE at up: no message on /nobody_talks yet"
        waiting = [d for d in diags if d.message.startswith("waiting for first message on /nobody_talks")]
        assert waiting and waiting[0].level == b"\x01" and "of 1.0 s)" in waiting[0].message


def test_hardening_startup_timeout_zero_disables_the_wait():
    with RosHarness("root: {condition: {name: up, topic: nobody_talks, type: std_msgs/msg/String, expr: 'true'}}\n",
                    startup_timeout=0.0, tick_rate_hz=20.0) as h:
        started = time.monotonic()
        h.spin_until(lambda: h.bt.state.last_result, timeout=3)
        assert time.monotonic() - started < 0.5 and h.bt.state.last_result.startswith("FAILURE")


# -- item 5: start-up parameters -----------------------------------------------------------
def test_hardening_integer_for_a_number_parameter_is_accepted(tmp_path, peer):
    """Item 5: -p tick_rate_hz:=100 aborted with InvalidParameterTypeException."""
    tree = tmp_path / "t.yaml"
    tree.write_text("root: {wait: {name: w, seconds: 100}}\n")
    ex = Subprocess(tmp_path, str(tree), "-p", "tick_rate_hz:=100", "-p", "status_period:=1")
    try:
        diags = watch_diagnostics(peer)
        peer.spin_until(lambda: diags and values(diags[-1][1])["tick_rate_hz"] == "100", timeout=20)
        request = SetParameters.Request()
        request.parameters = [ParameterMsg(name="tick_rate_hz", value=ParameterValue(
            type=ParameterType.PARAMETER_INTEGER, integer_value=50))]
        result = peer.call(SetParameters, "/bt_executor/set_parameters", request).results[0]
        assert result.successful, result.reason  # ros2 param set /bt_executor tick_rate_hz 50
        peer.spin_until(lambda: values(diags[-1][1])["tick_rate_hz"] == "50", timeout=5)
        assert ex.stop()[0] == 0
    finally:
        if ex.proc.poll() is None:
            ex.stop(signal.SIGKILL)


def test_hardening_integer_at_run_time_in_process():
    with RosHarness("root: {wait: 100}\n") as h:
        assert h.bt.set_parameters([Parameter("tick_rate_hz", value=40)])[0].successful
        assert h.bt.get_parameter("tick_rate_hz").value == 40.0 and h.bt.state.tick_rate_hz == 40.0
        result = h.bt.set_parameters([Parameter("tick_rate_hz", value=5000)])[0]
        assert not result.successful and "tick_rate_hz" in result.reason and "1000" in result.reason


BAD_STARTUP = [
    ("tick_rate_hz:=5000", "tick_rate_hz must be a number from 0.1 to 1000, got 5000.0"),
    ("tick_rate_hz:=0", "tick_rate_hz must be a number from 0.1 to 1000, got 0.0"),
    ("tick_rate_hz:=fast", "tick_rate_hz must be a number from 0.1 to 1000, got 'fast'"),
    ("autostart:=maybe", "autostart must be true or false, got 'maybe'"),
    ("on_finish:=never", "on_finish must be one of stop, restart, got 'never'"),
    ("executor:=multi", "executor must be one of lean, single, events, got 'multi'"),
    ("status_period:=-1.0", "status_period must be a number from 0.05 to 60, got -1.0"),
    ("early_tick_min_interval:=2", "early_tick_min_interval must be a number from 0 to 1, got 2.0"),
    ("startup_timeout:=-5", "startup_timeout must be a number from 0 to 3600, got -5.0"),
    ("allowed_tree_dirs:=/tmp", "allowed_tree_dirs must be a list of directories, got '/tmp'"),
    ("allowed_tree_dirs:=[relative/dir]", "allowed_tree_dirs must list absolute directories, got 'relative/dir'"),
]


def test_hardening_bad_startup_parameters_give_one_line_and_exit_2(tmp_path):
    """Item 5: 9 of 12 bad values exited with tracebacks; now one line, status 2."""
    tree = tmp_path / "t.yaml"
    tree.write_text("root: {wait: 100}\n")
    procs = [(arg, expected, subprocess.Popen(
        [BT_EXECUTOR, "--ros-args", "-p", f"tree_file:={tree}", "-p", arg],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ.copy(), text=True))
        for arg, expected in BAD_STARTUP]
    missing = subprocess.Popen([BT_EXECUTOR, "--ros-args", "--params-file", str(tmp_path / "nothere.yaml")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ.copy(), text=True)
    for arg, expected, proc in procs:
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 2, (arg, proc.returncode, out, err)
        lines = [line for line in (out + err).splitlines() if line.strip()]
        assert lines == [f"bt_executor: bad parameter: {expected}"], (arg, lines)
    out, err = missing.communicate(timeout=30)
    assert missing.returncode == 2
    assert [line for line in (out + err).splitlines() if line.strip()] == [
        f"bt_executor: --params-file {tmp_path / 'nothere.yaml'}: no such file"]


# -- item 8: strict JSON ------------------------------------------------------------------
def _strict(text: str):
    def refuse(name: str):
        raise ValueError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_hardening_tree_snapshot_is_strict_json_with_nan_and_inf_on_the_blackboard():
    with RosHarness("blackboard: {x: 1.5}\nroot: {wait: {name: w, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        docs = _tree_docs(h)
        h.spin_until(lambda: docs)
        h.tree.blackboard.data.update(x=math.nan, y=[math.inf, -math.inf, 2.0], z={"deep": math.nan})
        h.tree.blackboard.revision += 1
        h.spin_until(lambda: any('"y"' in d for d in docs), timeout=5)
        doc = _strict([d for d in docs if '"y"' in d][-1])
        assert doc["blackboard"] == {"x": None, "y": [None, None, 2.0], "z": {"deep": None}}


def test_hardening_tree_json_helpers():
    from bt_ros.ros.executor import safe_text, tree_json
    assert _strict(tree_json({"a": math.nan, "b": [1.0, math.inf]})) == {"a": None, "b": [1.0, None]}
    text = tree_json({"s": "x\ud800y"})
    text.encode("utf-8")  # publishable
    assert json.loads(text)["s"] == "x\ud800y"  # the escape is JSON's own, so viewers get it back
    assert safe_text("plain") == "plain" and safe_text("a\udcffb").encode("utf-8") == b"a\\udcffb"


def test_hardening_stop_and_reload_services_still_answer_after_an_error():
    with RosHarness("root: {wait: {name: w, seconds: 100}}\n", tick_rate_hz=20.0) as h:
        h.spin_until(lambda: h.tree.tick_count > 0)
        h.tree.root.tick = lambda: None
        h.spin_until(lambda: h.bt.state.error)
        client = h.peer.create_client(Trigger, "/bt_executor/reload")
        h.spin_until(client.service_is_ready)
        future = client.call_async(Trigger.Request())
        h.spin_until(future.done)
        assert future.result().success
        h.spin_until(lambda: h.bt.state.error == "" and h.tree.tick_count > 0 and h.tree.root.status is RUNNING)


def test_hardening_background_reload_under_the_events_executor(tmp_path, peer):
    """Item 1: the load is polled with a steady timer (the EventsExecutor has no guard
    conditions): a reload under executor:=events swaps the tree and SIGTERM exits 0."""
    first, second = tmp_path / "first.yaml", tmp_path / "second.yaml"
    first.write_text("root: {wait: {name: first, seconds: 100}}\n")
    second.write_text("root: {wait: {name: second, seconds: 100}}\n")
    ex = Subprocess(tmp_path, str(first), "-p", "executor:=events", "-p", "status_period:=0.2")
    try:
        diags = watch_diagnostics(peer)
        peer.spin_until(lambda: diags and diags[-1][1].message == "RUNNING: first", timeout=20)
        assert set_tree_file(peer, str(second)).successful
        peer.spin_until(lambda: diags[-1][1].message == "RUNNING: second", timeout=5)
        (tmp_path / "second.yaml").write_text("root: {wiat: 1}\n")
        assert peer.call(Trigger, "/bt_executor/reload").success
        peer.spin_until(lambda: "refused" in diags[-1][1].message, timeout=5)
        assert diags[-1][1].message.startswith("RUNNING: second")
        rc, took = ex.stop()
        assert rc == 0 and took < 5.0, (rc, took)
    finally:
        if ex.proc.poll() is None:
            ex.stop(signal.SIGKILL)
