"""Controlling a running executor without the ros2 CLI (``bt_ros list|status|start|stop|
reload|load``) and watch's rough edges, run as installed commands against one real
bt_executor subprocess shared by the tests (DDS on localhost only)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from bt_ros.control import MIN_DISCOVERY, settle

BIN = os.path.dirname(sys.executable)
BT_ROS = shutil.which("bt_ros") or os.path.join(BIN, "bt_ros")
BT_EXECUTOR = shutil.which("bt_executor") or os.path.join(BIN, "bt_executor")
NAME = f"/ctl_{os.getpid()}"  # unique on the domain, so another run's executor cannot answer
DOMAIN = os.environ["ROS_DOMAIN_ID"]

LONG = """
blackboard: {count: 7}
root: {sequence: {name: main, children: [{wait: {name: long_wait, seconds: 1000}}]}}
"""
GOOD = """
root: {sequence: {name: other, children: [{wait: {name: a, seconds: 1000}}, {always_success: {}}]}}
"""
BAD = """
root: {sequence: [{chek: {}}]}
"""


def run(*args: str, timeout: float = 30, cwd: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([BT_ROS, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=os.environ.copy())


def ignoring_sigint() -> None:
    """What bash does to a background job (``bt_ros watch &``): SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Lines:
    """A child's output pipe read by a thread, so tests can wait for a line with a deadline."""

    def __init__(self, pipe) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for line in pipe:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float = 15.0, after: int = 0) -> int:
        """Index of the first line from ``after`` on that contains ``text``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for i in range(after, len(self.lines)):
                if text in self.lines[i]:
                    return i
            time.sleep(0.05)
        raise AssertionError(f"no line with {text!r} within {timeout} s; got:\n" + "\n".join(self.lines))


def stop_child(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
        raise AssertionError(f"{proc.args} did not end within {timeout} s of signal {sig}") from None


# -- before the executor starts: the domain is empty ------------------------------------
def test_watch_discovery_timeout_is_honoured():
    started = time.monotonic()
    result = run("watch", "--discovery-timeout", "1")
    elapsed = time.monotonic() - started
    assert result.returncode == 1, result.stderr
    assert "no bt_executor found within 1 s" in result.stderr
    # Was at least MIN_DISCOVERY (3.5 s) of searching plus start-up; now 1 s plus start-up.
    assert elapsed < MIN_DISCOVERY, f"searched {elapsed:.1f} s"


def test_list_says_so_when_no_executor_runs():
    result = run("list", "--timeout", "1")
    assert result.returncode == 1
    assert result.stderr.strip() == f"no executor on ROS domain {DOMAIN} (looked for */tree topics)"


def test_discovery_settles_within_the_timeout_even_while_the_list_keeps_changing():
    now = [0.0]
    looks = [0]

    def look() -> list[str]:
        looks[0] += 1
        return [f"/ex_{looks[0]}"]  # a new list at every look: never stable

    def spin(seconds: float) -> None:
        now[0] += seconds

    assert settle(look, spin, 1.0, clock=lambda: now[0]) == [f"/ex_{looks[0]}"]
    assert now[0] == pytest.approx(1.0)
    now[0] = 0.0
    assert settle(lambda: ["/a"], spin, 8.0, clock=lambda: now[0]) == ["/a"]
    assert now[0] == pytest.approx(MIN_DISCOVERY, abs=0.11)  # a stable list ends the search early


# -- one executor for the rest ----------------------------------------------------------
@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    d = tmp_path_factory.mktemp("control")
    for name, text in (("long.yaml", LONG), ("good.yaml", GOOD), ("bad.yaml", BAD)):
        (d / name).write_text(textwrap.dedent(text))
    return d


@pytest.fixture(scope="module")
def executor(trees):
    from diagnostic_msgs.msg import DiagnosticArray

    from ros_helpers import Peer

    log = open(trees / "executor.log", "w")
    proc = subprocess.Popen([BT_EXECUTOR, "--ros-args", "-p", f"tree_file:={trees / 'long.yaml'}",
                             "-r", f"__node:={NAME[1:]}"], stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())
    try:
        with Peer() as peer:  # up and reporting before the first verb looks for it
            names: set = set()
            peer.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: names.update(s.name for s in m.status), 20)
            peer.spin_until(lambda: NAME in names, timeout=20)
        yield proc
    finally:
        code = stop_child(proc, timeout=15)
        log.close()
        assert code == 0, (trees / "executor.log").read_text()


def status_of(*args: str) -> list[str]:
    result = run("status", NAME, *args)
    assert result.returncode == 0, result.stderr
    return result.stdout.splitlines()


def test_list_names_the_executor_its_root_status_and_tree_file(executor, trees):
    result = run("list")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [NAME, "RUNNING", "running", str(trees / "long.yaml")]


def test_status_once_prints_level_message_and_values_of_the_only_executor(executor, trees):
    result = run("status")  # NODE left out: the only executor on the domain
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == f"{NAME}  OK  RUNNING: main/long_wait"
    assert f"  tree_file: {trees / 'long.yaml'}" in lines and "  state: running" in lines and "  root: RUNNING" in lines
    assert not any(line.startswith("  main/long_wait:") for line in lines)  # node statuses only with --all
    assert "  main/long_wait: RUNNING" in status_of("--all")


def test_stop_halts_the_tree_and_start_runs_it_again(executor, trees):
    stopped = run("stop", NAME)
    assert stopped.returncode == 0, stopped.stderr
    assert stopped.stdout.strip() == "stopped; halted 2 running node(s)"
    lines = status_of()
    assert lines[0].startswith(f"{NAME}  WARN  stopped")
    assert "  state: stopped" in lines and "  root: IDLE" in lines
    held = run("load", NAME, str(trees / "good.yaml"))  # a stopped executor stays stopped with a new tree
    assert held.returncode == 0, held.stderr
    assert held.stdout.strip() == f"loaded {trees / 'good.yaml'} (3 nodes); stopped by ~/stop: 'bt_ros start {NAME}' runs it"
    started = run("start", NAME)
    assert started.returncode == 0, started.stderr
    assert started.stdout.strip() == f"started {trees / 'good.yaml'}"
    assert status_of()[0] == f"{NAME}  OK  RUNNING: other/a"
    assert run("load", NAME, str(trees / "long.yaml")).returncode == 0


def test_status_follow_prints_each_change_and_ends_on_sigint_in_the_background(executor):
    proc = subprocess.Popen([BT_ROS, "status", NAME, "--follow"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=os.environ.copy(), preexec_fn=ignoring_sigint)
    try:
        out = Lines(proc.stdout)
        first = out.wait_for(f"{NAME}  OK  RUNNING: main/long_wait")
        assert run("stop", NAME).returncode == 0
        halted = out.wait_for(f"{NAME}  WARN  stopped", after=first + 1)
        assert run("start", NAME).returncode == 0
        out.wait_for(f"{NAME}  OK  RUNNING: main/long_wait", after=halted + 1)
    finally:
        code = stop_child(proc, signal.SIGINT)
    assert code == 0


def test_reload_reports_the_reloaded_tree(executor, trees):
    result = run("reload", NAME)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == f"loaded {trees / 'long.yaml'} (2 nodes)"


def test_load_of_a_good_file_waits_until_it_is_loaded(executor, trees):
    result = run("load", NAME, "good.yaml", cwd=str(trees))  # a relative FILE is made absolute
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"loaded {trees / 'good.yaml'} (3 nodes)"
    lines = status_of()
    assert lines[0] == f"{NAME}  OK  RUNNING: other/a" and f"  tree_file: {trees / 'good.yaml'}" in lines
    back = run("load", NAME, str(trees / "long.yaml"))
    assert back.returncode == 0 and back.stdout.strip() == f"loaded {trees / 'long.yaml'} (2 nodes)", back.stderr


def test_load_of_a_refused_file_exits_one_with_the_reason(executor, trees):
    bad = trees / "bad.yaml"
    for _ in range(2):  # the second refusal reads like the first: still an answer, not a timeout
        result = run("load", NAME, str(bad))
        assert result.returncode == 1, result.stdout + result.stderr
        assert result.stderr.strip() == (f"tree_file '{bad}': 1 error(s): {bad}:2:20: error: [sequence] "
                                         "unknown node kind 'chek' (did you mean 'check'?)")
    missing = run("load", NAME, str(trees / "missing.yaml"))  # refused in the set_parameters reply
    assert missing.returncode == 1
    assert missing.stderr.strip() == f"tree_file '{trees / 'missing.yaml'}': file not found"
    lines = status_of()
    assert lines[0].startswith(f"{NAME}  WARN  RUNNING: main/long_wait; refused a new tree")
    assert f"  tree_file: {trees / 'long.yaml'}" in lines


def test_a_missing_node_times_out_with_one_line(executor):
    started = time.monotonic()
    result = run("stop", "/nobody", "--timeout", "4")  # 4 s: under load, discovering NAME took over 2 s
    assert result.returncode == 2
    assert result.stderr.strip() == f"bt_ros stop: no executor /nobody on ROS domain {DOMAIN} (seen: {NAME})"
    assert time.monotonic() - started < 8


def test_control_usage_errors_exit_two():
    assert run("load").returncode == 2
    assert run("status", "--timeout", "0").returncode == 2


def test_load_node_may_be_left_out_with_file_alone():
    from bt_ros.cli import build_parser

    alone = build_parser().parse_args(["load", "t.yaml"])
    assert (alone.node, alone.file) == (None, "t.yaml")
    both = build_parser().parse_args(["load", "/ex", "t.yaml", "--timeout", "3"])
    assert (both.node, both.file, both.timeout) == ("/ex", "t.yaml", 3.0)


def test_watch_says_what_it_waits_for_when_the_named_executor_is_missing(executor):
    proc = subprocess.Popen([BT_ROS, "watch", "/nobody"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=os.environ.copy())
    try:
        out = Lines(proc.stdout)
        out.wait_for("waiting for /nobody/tree (no such executor seen yet)")
        out.wait_for(f"executors seen: {NAME}")
        time.sleep(0.5)
        assert proc.poll() is None  # it keeps waiting: the executor may start later
    finally:
        code = stop_child(proc, signal.SIGTERM)
    assert code == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_watch_started_in_the_background_ends_cleanly_on(sig, executor):
    proc = subprocess.Popen([BT_ROS, "watch", NAME], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=os.environ.copy(), preexec_fn=ignoring_sigint)
    try:
        Lines(proc.stdout).wait_for(f"{NAME}  RUNNING")
    finally:
        code = stop_child(proc, sig)
    assert code == 0
