"""Recording with the real executor: a demo run against the simulated robot replays as
the executor ran it, and a record_file that cannot be written is refused while the
executor runs on."""
from __future__ import annotations

import json
import os
import re

from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bt_ros.demo import SIM_PARAMS
from bt_ros.recording import Recording
from bt_ros.recording.recorder import Recorder

from conftest import TREES
from ros_helpers import ExecutorProcess, Peer, RosHarness, SimInThread

SPEED = 4.0
EVERY = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def sim_params(speed: float) -> dict:
    out = {}
    for key, value in SIM_PARAMS.items():
        if key in ("motion_time", "gripper_time"):
            value = value / speed
        elif key in ("battery_drain_rate", "battery_charge_rate"):
            value = value * speed
        out[key] = value
    return out


def shown(item: dict, out: dict | None = None) -> dict:
    """path -> (status, reason, state-machine state and details): what a viewer shows of each node."""
    out = {} if out is None else out
    machine = item.get("kind") == "state_machine"
    out[item["path"]] = (item["status"], item.get("reason"), (item.get("extra") or {}).get("state"),
                         item.get("details") if machine else None)
    for child in item.get("children") or ():
        shown(child, out)
    return out


def test_a_recorded_demo_run_replays_as_the_executor_ran_it(tmp_path):
    record = str(tmp_path / "demo.btrec")
    docs: list[dict] = []
    with SimInThread(**sim_params(SPEED)), Peer("recording_probe") as peer:
        peer.node.create_subscription(String, "/bt_executor/tree", lambda m: docs.append(json.loads(m.data)), EVERY)
        ex = ExecutorProcess(str(tmp_path), os.path.join(TREES, "demo.yaml"), "-p", f"record_file:={record}",
                             "-p", "tree_topic_period:=0.0", "-p", "tick_rate_hz:=10.0", "-p", "autostart:=false")
        try:
            # Start once this probe hears ~/tree (its latched first snapshot): it then sees every tick.
            peer.spin_until(lambda: docs, timeout=20)
            assert peer.call(Trigger, "/bt_executor/start").success
            peer.spin_until(lambda: docs and docs[-1].get("last_result") == "SUCCESS"
                            or "tree finished" in ex.output(), timeout=40)
            peer.spin(0.3)
        finally:
            code = ex.stop()
    log = ex.output()
    assert code == 0 and "tree finished: SUCCESS" in log, log
    assert f"recording every run to {record}" in log

    with Recording.open(record) as rec:
        # Every snapshot the executor published equals the recording's state after that tick.
        ticks = [d for d in docs if d.get("root") and d.get("tick")]
        assert len(ticks) > 30
        for doc in ticks:
            t = rec.time_of_tick(doc["tick"])
            assert t is not None, doc["tick"]
            replayed = rec.state_at(t)
            assert shown(replayed["root"]) == shown(doc["root"]), f"tick {doc['tick']}"
            assert replayed["blackboard"] == doc["blackboard"] and replayed["running"] == doc["running"]
        final = rec.state_at(rec.span()[1])
        assert final["last_result"] == "SUCCESS" and final["status"] == "SUCCESS"

        # The state machine's transitions, as the executor logged them, in order.
        logged = re.findall(r"\]: (robot: \S+ -> \S+ \(.*\))$", log, re.MULTILINE)
        recorded = [f"{machine}: {v['from']} -> {v['to']} ({v['trigger']})" for _t, machine, v in rec.notes("state")]
        assert logged and recorded == logged

        everything = rec.transitions(*rec.span())
        # The log leaf ran once per attempt at an object (its lines are in the executor's log), though a
        # viewer sees it SUCCESS all along from the second object on: each run is recorded.
        log_leaf = [tr for tr in everything if tr.path.endswith("/log_0") and tr.new == "SUCCESS"]
        assert len(log_leaf) == len(re.findall(r"picking object \d of 3", log)) >= 3
        seen_changes = sum(1 for a, b in zip(ticks, ticks[1:])
                           if shown(a["root"]).get(log_leaf[0].path, ("IDLE",))[0] != "SUCCESS"
                           and shown(b["root"]).get(log_leaf[0].path, ("IDLE",))[0] == "SUCCESS")
        assert seen_changes < len(log_leaf)

        # Inside the one tick in which the battery condition fires: the condition's answer,
        # the halt of what nominal was doing, and the first steps of charging.
        fired = next(tr for tr in everything if tr.path == "robot/battery_low" and tr.new == "SUCCESS")
        same_tick = [tr for tr in everything if tr.t == fired.t]
        assert any(tr.path.startswith("robot[nominal]") and (tr.old, tr.new) == ("RUNNING", "IDLE") for tr in same_tick)
        assert any(tr.path.startswith("robot[charging]") and tr.old == "IDLE" for tr in same_tick)
        failures = [tr for tr in everything if tr.new == "FAILURE" and "pregrasp" in tr.path]
        assert failures and all(tr.reason for tr in failures)


TREE = """
root:
  sequence:
    - wait: {seconds: 0.05}
    - always_success: {}
"""


def test_a_record_file_that_cannot_be_written_is_refused_and_the_tree_still_runs(tmp_path, capfd):
    precious = tmp_path / "notes.txt"
    precious.write_text("keep me")
    for bad, why in ((str(tmp_path / "missing" / "r.btrec"), "does not exist"), (str(tmp_path), "not a regular file"),
                     ("/dev/null", "not a regular file"), (str(precious), "not a bt_ros recording")):
        with RosHarness(TREE, record_file=bad) as h:
            assert h.spin_until(lambda: h.bt.state.runs >= 1, timeout=10)
            assert h.tree.root.status.name == "SUCCESS"
            assert not any(isinstance(o, Recorder) for o in h.bt.observers)
        err = capfd.readouterr().err
        assert "record_file refused" in err and why in err, err
    assert precious.read_text() == "keep me"


def test_record_file_is_read_only_and_a_good_one_records(tmp_path):
    path = str(tmp_path / "ok.btrec")
    with RosHarness(TREE, record_file=path, record_max_mb=5.0) as h:
        assert h.spin_until(lambda: h.bt.state.runs >= 1, timeout=10)
        result = h.bt.set_parameters([Parameter("record_file", value=str(tmp_path / "elsewhere.btrec"))])[0]
        assert not result.successful and "read-only" in result.reason
        assert h.bt.get_parameter("record_file").value == path
    with Recording.open(path) as rec:
        assert [tr.new for tr in rec.transitions(*rec.span()) if tr.path == "sequence"] == ["RUNNING", "SUCCESS"]
        assert rec.meta["node"] == "/bt_executor"
    assert not os.path.exists(str(tmp_path / "elsewhere.btrec"))
