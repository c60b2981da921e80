"""The newcomer's path: `bt_ros demo`, `bt_ros watch` and `bt_ros render`, run as
installed commands against real processes (DDS on localhost only)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import xml.dom.minidom

import pytest

from conftest import TREES

BIN = os.path.dirname(sys.executable)
BT_ROS = shutil.which("bt_ros") or os.path.join(BIN, "bt_ros")
BT_EXECUTOR = shutil.which("bt_executor") or os.path.join(BIN, "bt_executor")


def run(*args: str, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([BT_ROS, *args], capture_output=True, text=True, timeout=timeout, env=env or os.environ.copy())


BT_ROS_SIM = shutil.which("bt_ros_sim") or os.path.join(BIN, "bt_ros_sim")


def assert_the_demo_run(result: subprocess.CompletedProcess) -> None:
    """What a run of the demo at --speed 4 shows, whatever else runs on the domain."""
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.strip().splitlines()
    summary = lines[-1]
    assert summary.startswith("Mission complete: SUCCESS.")
    assert "picked 3 of 3 objects" in summary
    assert "went to charge 1 time mid-mission" in summary
    assert "nominal -> charging (when robot/battery_low succeeded)" in summary
    assert "Failures recovered: 3 (" in summary and "not in the pre-grasp pose" in summary
    assert any("state charging: robot[charging]/dock" in line for line in lines)
    assert any("/grasp/ensure_pregrasp/pregrasp/correct/approach_again" in line for line in lines)
    namespace = f"/bt_ros_demo_{lines[0].rsplit('/bt_ros_demo_', 1)[1]}"
    assert lines[1] == f"watch it from another terminal: bt_ros watch {namespace}/bt_executor"


def demo_env(tmp_path) -> dict:
    env = os.environ.copy()
    env["TMPDIR"] = str(tmp_path)  # where the demo makes its log directory
    return env


def test_the_demo_completes_the_mission_and_summarises_it(tmp_path):
    started = time.monotonic()
    result = run("demo", "--headless", "--speed", "4", "--timeout", "90", env=demo_env(tmp_path))
    assert_the_demo_run(result)
    assert time.monotonic() - started < 60
    assert not list(tmp_path.glob("bt_ros_demo_*")), "the demo left its log directory behind"
    assert "logs" not in result.stdout  # nothing kept, nothing to point at


@pytest.fixture()
def leftovers(tmp_path):
    """A bt_executor whose tree fails at once (and restarts) and a bt_ros_sim, both in the root namespace."""
    tree = tmp_path / "fails.yaml"
    tree.write_text("root: {check: {name: never, expr: 'false'}}\n")
    procs = [subprocess.Popen([BT_EXECUTOR, "--ros-args", "-p", f"tree_file:={tree}", "-p", "on_finish:=restart"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy()),
             subprocess.Popen([BT_ROS_SIM], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())]
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from ros_helpers import Peer

    with Peer() as peer:  # both up and answering before the demo starts
        trees: list = []
        peer.node.create_subscription(String, "/bt_executor/tree", trees.append, 10)
        peer.spin_until(lambda: trees, timeout=20)
        assert peer.node.create_client(Trigger, "/move_to_object").wait_for_service(20)
    yield procs
    for proc in procs:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=15)


def test_the_demo_shows_the_same_run_whatever_else_runs_on_the_domain(leftovers, tmp_path):
    """A leftover executor's failure used to be reported as the demo's, and a leftover
    simulator answered the demo's calls (more charges, more failures)."""
    result = run("demo", "--headless", "--speed", "4", "--timeout", "90", env=demo_env(tmp_path))
    assert_the_demo_run(result)
    assert all(proc.poll() is None for proc in leftovers)  # the demo leaves others' processes alone


def children_of(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    stat = f.read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize(("signum", "keep"), [(signal.SIGTERM, True), (signal.SIGHUP, False)], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_to_the_demo_alone_stops_its_simulator_and_executor(signum, keep, tmp_path):
    """SIGTERM or SIGHUP to the demo's process used to leave both children running."""
    args = ["demo", "--headless", "--timeout", "60"] + (["--keep-logs"] if keep else [])
    proc = subprocess.Popen([BT_ROS, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=demo_env(tmp_path))
    try:
        first = proc.stdout.readline()  # printed once both children are started
        assert first.startswith("bt_ros demo: "), first + proc.stderr.read()
        deadline = time.monotonic() + 20
        children: list[int] = []
        while len(children) < 2 and time.monotonic() < deadline:
            children = children_of(proc.pid)
            time.sleep(0.1)
        assert len(children) == 2
        time.sleep(2.0)  # mid-mission: both have started their ROS work
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, out + err
    assert not [pid for pid in children if alive(pid)], "a child of the demo outlived it"
    name = signal.Signals(signum).name
    assert f"demo stopped by {name}" in out
    kept = list(tmp_path.glob("bt_ros_demo_*"))
    if keep:
        assert out.strip().splitlines()[-1] == f"logs kept in {kept[0]}"
        assert f"logs in {kept[0]}" in first
        logs = {p.name: p.read_text() for p in kept[0].iterdir()}
        assert set(logs) == {"bt_ros_sim.log", "bt_executor.log"}
        for text in logs.values():  # both stopped cleanly, not killed
            assert "Traceback" not in text and "never retrieved" not in text, text
    else:
        assert not kept


def test_the_demo_refuses_a_missing_or_invalid_tree_at_once(tmp_path):
    started = time.monotonic()
    missing = run("demo", "--headless", "--tree", str(tmp_path / "nope.yaml"), timeout=30)
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [f"bt_ros demo: no tree file {tmp_path / 'nope.yaml'} (no such file)"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("root:\n  sequence:\n    children:\n      - sequnce: {children: []}\n      - check: {expr: 'x >'}\n")
    invalid = run("demo", "--headless", "--tree", str(bad), timeout=30)
    assert invalid.returncode == 1
    errors = invalid.stderr.strip().splitlines()
    assert len(errors) == 2, invalid.stderr
    assert errors[0].startswith(f"{bad}:4:") and "unknown node kind 'sequnce'" in errors[0]
    assert errors[1].startswith(f"{bad}:5:")
    assert invalid.stdout == "" and missing.stdout == ""  # nothing started
    assert time.monotonic() - started < 20


@pytest.fixture()
def executor(tmp_path):
    procs = []

    def start(name: str = "bt_executor") -> subprocess.Popen:
        tree = tmp_path / f"{name}.yaml"
        tree.write_text("blackboard: {count: 7}\nroot: {sequence: {name: main, children: [{wait: {name: long_wait, seconds: 1000}}]}}\n")
        proc = subprocess.Popen([BT_EXECUTOR, "--ros-args", "-p", f"tree_file:={tree}", "-r", f"__node:={name}"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=15)


def test_watch_prints_a_snapshot_of_the_only_executor_when_not_on_a_terminal(executor):
    executor()
    result = run("watch", "--once", timeout=60)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.startswith("/bt_executor  RUNNING  running")
    assert "* → main" in out and "* wait long_wait (1000 s)" in out
    assert "count = 7" in out
    assert "\x1b[" not in out  # no colour codes into a pipe


def test_watch_lists_the_executors_when_several_run_and_none_is_named(executor):
    executor("left")
    executor("right")
    from diagnostic_msgs.msg import DiagnosticArray

    from ros_helpers import Peer

    with Peer() as peer:  # both are up and publishing before watch looks
        names: set = set()
        peer.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: names.update(s.name for s in m.status), 20)
        peer.spin_until(lambda: {"/left", "/right"} <= names, timeout=20)
    result = run("watch", "--discovery-timeout", "15", timeout=60)
    assert result.returncode == 2
    assert "bt_ros watch /left" in result.stdout and "bt_ros watch /right" in result.stdout
    named = run("watch", "/right", "--once", timeout=60)
    assert named.returncode == 0 and named.stdout.startswith("/right  RUNNING")


def test_watch_says_so_when_no_executor_runs():
    env = os.environ.copy()
    env["ROS_DOMAIN_ID"] = str((int(env["ROS_DOMAIN_ID"]) + 1) % 100)  # an empty domain
    result = run("watch", timeout=60, env=env)
    assert result.returncode == 1
    assert "no bt_executor found" in result.stderr


def test_watch_redraws_in_place_on_a_terminal_and_stops_cleanly_on_ctrl_c(executor):
    tmux = shutil.which("tmux")
    if tmux is None:
        pytest.skip("tmux is not installed")
    executor()
    session = f"bt_ros_watch_{os.getpid()}"
    env_args = [f"{k}={v}" for k, v in os.environ.items() if k.startswith(("ROS_", "LD_LIBRARY_PATH", "PATH", "HOME", "PYTHON"))]
    subprocess.run([tmux, "new-session", "-d", "-s", session, "-x", "120", "-y", "40",
                    "env", *env_args, BT_ROS, "watch"], check=True, timeout=10)
    try:
        screen = ""
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and "long_wait" not in screen:
            time.sleep(0.3)
            screen = subprocess.run([tmux, "capture-pane", "-t", session, "-p"], capture_output=True, text=True).stdout
        assert "/bt_executor  RUNNING" in screen and "* wait long_wait" in screen
        subprocess.run([tmux, "send-keys", "-t", session, "C-c"], check=True, timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            alive = subprocess.run([tmux, "has-session", "-t", session], capture_output=True).returncode == 0
            if not alive:
                break
            time.sleep(0.2)
        assert not alive, "bt_ros watch did not exit on Ctrl-C"
    finally:
        subprocess.run([tmux, "kill-session", "-t", session], capture_output=True)


def test_render_draws_an_svg_with_graphviz(tmp_path):
    if shutil.which("dot") is None:
        pytest.skip("graphviz is not installed")
    out = tmp_path / "demo.svg"
    result = run("render", os.path.join(TREES, "demo.yaml"), "-o", str(out))
    assert result.returncode == 0, result.stderr
    svg = xml.dom.minidom.parse(str(out))
    texts = " ".join(t.firstChild.data for t in svg.getElementsByTagName("text") if t.firstChild)
    assert "charging" in texts and "when battery_low" in texts and "close_gripper" in texts


def test_render_explains_what_is_missing_without_graphviz(tmp_path):
    env = os.environ.copy()
    env["PATH"] = BIN  # the venv only: no dot
    result = run("render", os.path.join(TREES, "pick.yaml"), "-o", str(tmp_path / "x.svg"), env=env)
    assert result.returncode == 1
    assert "needs Graphviz's 'dot' program" in result.stderr and "bt_ros dot FILE" in result.stderr
    bad = run("render", os.path.join(TREES, "pick.yaml"), "-o", str(tmp_path / "x.gif"), env=env)
    assert bad.returncode == 2 and ".svg, .png or .pdf" in bad.stderr
