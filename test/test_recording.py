"""Recording and replay without ROS: what the recorder captures (every node call, halts
inside a tick included), that seeking rebuilds the tree exactly, rotation, the bounded
queue, refusals, and the bt_ros log / replay / watch --replay commands."""
from __future__ import annotations

import io
import os
import sqlite3
import textwrap
import threading
import time

import pytest

from bt_ros import RUNNING, ManualClock, load_string
from bt_ros.cli import main as bt_ros_main
from bt_ros.recording import Recording, RecordingError, Transition
from bt_ros.recording.cli import watch_replay
from bt_ros.recording.recorder import Recorder
from bt_ros.recording.store import Store, StoreError, check_path


class Recorded:
    """A tree ticked on a manual clock with a Recorder, as the executor drives one."""

    def __init__(self, text: str, path: str, dt: float = 0.1, pace: bool = True, **store_options) -> None:
        self.tree = load_string(textwrap.dedent(text), filename="t.yaml")
        self.clock = ManualClock(100.0)
        self.tree.bind(clock=self.clock)
        self.path = path
        self.store = Store(path, meta={"node": "/test"}, **store_options)
        self.recorder = Recorder(self.store, self.clock)
        self.recorder.tree_installed(self.tree, "t.yaml")
        self.dt = dt
        #: Wait for the writer when it is behind (ticks here come faster than any robot's).
        self.pace = pace
        self.snapshots: list[tuple[float, dict]] = []

    def tick(self, n: int = 1, stop_when_done: bool = False):
        status = self.tree.status
        for _ in range(n):
            self.clock.advance(self.dt)
            status = self.tree.tick()
            self.recorder.ticked(self.tree, status)
            self.snapshots.append((self.clock(), self.tree.snapshot()))
            deadline = time.monotonic() + 5
            while self.pace and len(self.store.queue) > 256 and time.monotonic() < deadline:
                time.sleep(0.001)
            if stop_when_done and status is not RUNNING:
                break
        return status

    def halt(self, why: str = "by ~/stop") -> None:
        self.clock.advance(self.dt)
        self.tree.halt()
        self.recorder.halted(self.tree, why)
        self.snapshots.append((self.clock(), self.tree.snapshot()))

    def close(self) -> Recording:
        self.recorder.close()
        return Recording.open(self.path)


def flat(item: dict, out: dict | None = None) -> dict:
    """path -> (status, reason, state-machine state and details) of a snapshot's root."""
    out = {} if out is None else out
    machine = item.get("kind") == "state_machine"
    out[item["path"]] = (item["status"], item.get("reason"), (item.get("extra") or {}).get("state"),
                         item.get("details") if machine else None)
    for child in item.get("children") or ():
        flat(child, out)
    return out


def steps(transitions: list[Transition]) -> list[tuple[str, str, str]]:
    return [(tr.path, tr.old, tr.new) for tr in transitions]


CHAIN = """
root:
  state_machine:
    name: m
    initial: a
    states:
      a: {always_success: {name: a_done}}
      b: {always_success: {name: b_done}}
      c: {wait: {name: c_wait, seconds: 0.25}}
    transitions:
      - {from: a, to: b, on: SUCCESS}
      - {from: b, to: c, on: SUCCESS}
      - {from: c, to: a, on: SUCCESS}
"""


def test_transitions_inside_one_tick_are_all_recorded(tmp_path):
    # One tick runs a, b and starts c; at the fourth c ends and the chain runs a and b
    # again (SUCCESS -> SUCCESS: new runs) and restarts c, all inside that tick. At the
    # end of each tick only c (RUNNING) differs from before: a sampler sees nothing.
    run = Recorded(CHAIN, str(tmp_path / "chain.btrec"))
    run.tick(4)
    run.halt()
    rec = run.close()
    got = rec.transitions(*rec.span())
    by_time: dict[float, list] = {}
    for tr in got:
        by_time.setdefault(round(tr.t - 100.0, 3), []).append((tr.tick, tr.path, tr.old, tr.new))
    assert by_time.pop(0.1) == [(1, "m[a]", "IDLE", "SUCCESS"), (1, "m[b]", "IDLE", "SUCCESS"),
                                (1, "m[c]", "IDLE", "RUNNING"), (1, "m", "IDLE", "RUNNING")]
    assert by_time.pop(0.4) == [(4, "m[c]", "RUNNING", "SUCCESS"), (4, "m[a]", "SUCCESS", "SUCCESS"),
                                (4, "m[b]", "SUCCESS", "SUCCESS"), (4, "m[c]", "SUCCESS", "RUNNING")]
    # the halt from outside (after tick 4): deepest first
    assert by_time.pop(0.5) == [(4, "m[c]", "RUNNING", "IDLE"), (4, "m", "RUNNING", "IDLE")]
    assert by_time == {}  # ticks 2 and 3: c still waiting, nothing else was called
    states = [(v["from"], v["to"]) for _t, _k, v in rec.notes("state")]
    assert states == [("a", "b"), ("b", "c"), ("c", "a"), ("a", "b"), ("b", "c")]
    assert [w for _t, _k, w in rec.notes("halted")] == ["by ~/stop"]
    rec.close()


def test_a_halt_inside_a_tick_and_each_failure_reason_are_recorded(tmp_path):
    text = """
    root:
      reactive_sequence:
        name: guard
        children:
          - status_queue: {name: ok, queue: [SUCCESS, SUCCESS, FAILURE]}
          - status_queue: {name: work, queue: [RUNNING, RUNNING, RUNNING]}
    """
    run = Recorded(text, str(tmp_path / "r.btrec"))
    run.tick(3)
    rec = run.close()
    third = [(tr.path, tr.old, tr.new, tr.reason) for tr in rec.transitions(*rec.span()) if tr.tick == 3]
    assert third[0][:3] == ("guard/ok", "SUCCESS", "FAILURE")
    assert third[1:] == [("guard/work", "RUNNING", "IDLE", None), ("guard", "RUNNING", "FAILURE", None)]
    reason = run.tree.by_path["guard/ok"].reason
    assert reason and third[0][3] == reason
    # the ok condition ran three times: each run is one transition, though two left it SUCCESS
    assert [tr.tick for tr in rec.transitions(*rec.span()) if tr.path == "guard/ok"] == [1, 2, 3]
    rec.close()


MIXED = """
blackboard: {n: 0, low: false}
root:
  state_machine:
    name: robot
    initial: work
    states:
      work:
        reactive_fallback:
          name: mission
          children:
            - check: {name: done, expr: "n >= 6"}
            - repeat:
                name: again
                count: -1
                child:
                  sequence:
                    name: body
                    children:
                      - set: {name: count, values: {n: "n + 1", low: "n % 3 == 2"}}
                      - retry:
                          attempts: 3
                          child:
                            fallback:
                              children:
                                - status_queue: {name: flaky, queue: [FAILURE, SUCCESS, RUNNING, SUCCESS], eventually: SUCCESS}
                                - always_failure: {name: never}
                      - parallel:
                          name: both
                          success_threshold: 2
                          children:
                            - wait: {name: w1, seconds: 0.2}
                            - timeout:
                                seconds: 5
                                child: {wait: {name: w2, seconds: 0.3}}
      charge:
        sequence:
          - wait: {name: dock, seconds: 0.2}
          - set: {name: charged, values: {low: "false"}}
    transitions:
      - {from: work, to: charge, when: {check: {name: battery_low, expr: "low"}}}
      - {from: charge, to: work, on: SUCCESS}
      - {from: work, to: finished, on: SUCCESS}
    final: {finished: SUCCESS}
"""


def test_seeking_rebuilds_the_tree_as_it_was_at_every_tick(tmp_path):
    run = Recorded(MIXED, str(tmp_path / "mixed.btrec"))
    status = run.tick(200, stop_when_done=True)
    assert status.name == "SUCCESS"
    rec = run.close()
    assert len(run.snapshots) > 20
    assert ("work", "charge") in [(v["from"], v["to"]) for _t, _k, v in rec.notes("state")]
    assert any(tr.path.endswith("flaky") and tr.new == "FAILURE" for tr in rec.transitions(*rec.span()))
    for t, snap in run.snapshots:
        doc = rec.state_at(t)
        assert flat(doc["root"]) == flat(snap["root"]), f"at t={t}"
        assert doc["blackboard"] == snap["blackboard"]
        assert doc["status"] == snap["status"] and doc["tick"] == snap["tick"]
        # between two ticks, the state of the earlier one
        assert flat(rec.state_at(t + run.dt / 2)["root"]) == flat(snap["root"])
    last = rec.state_at(run.snapshots[-1][0] + 100)
    assert last["last_result"] == "SUCCESS" and last["running"] == []
    before = rec.state_at(0.0)
    assert "root" not in before and before["replay"]["t"] == 0.0
    rec.close()


def test_next_and_previous_failure_and_the_root_strip(tmp_path):
    text = """
    root:
      retry:
        attempts: 3
        child: {status_queue: {name: try, queue: [RUNNING, FAILURE, RUNNING, FAILURE, RUNNING, SUCCESS]}}
    """
    run = Recorded(text, str(tmp_path / "f.btrec"))
    run.tick(6)
    rec = run.close()
    t0, t1 = rec.span()
    first = rec.next_transition(t0 - 1, "FAILURE")
    assert first is not None and first.path == "retry/try" and first.tick == 2
    second = rec.next_transition(first.t, "FAILURE")
    assert second is not None and second.tick == 4
    assert rec.next_transition(second.t, "FAILURE") is None
    assert rec.prev_transition(second.t, "FAILURE") == first
    nxt = rec.next_transition(first.t)
    assert nxt is not None and (nxt.tick, nxt.old, nxt.new) == (3, "FAILURE", "RUNNING")
    everything = rec.transitions(t0, t1)
    assert rec.next_transition(t0 - 1) == everything[0] and rec.prev_transition(t1 + 1) == everything[-1]
    assert rec.prev_transition(nxt.t) == everything[everything.index(nxt) - 1]
    assert rec.next_transition(t1) is None and rec.prev_transition(t0) is None
    assert rec.next_transition(t0 - 1, "RUNNING").path == "retry/try"
    strip = rec.root_strip(6)
    assert len(strip) == 6 and strip[0][0] == t0
    assert strip[-1][1] == "SUCCESS" and {s for _t, s in strip[:-1]} == {"RUNNING"}
    rec.close()


BUSY = """
blackboard: {n: 0}
root:
  repeat:
    count: -1
    child:
      sequence:
        children:
          - set: {values: {n: "n + 1"}}
""" + "".join(f"          - check: {{name: c{i}, expr: \"n % {i + 2} != 0\"}}\n" for i in range(40))


def test_rotation_keeps_the_two_files_under_the_limit(tmp_path):
    path = str(tmp_path / "rot.btrec")
    big = BUSY.replace("blackboard: {n: 0}", 'blackboard: {n: 0, s: "", pad: "abcdefghij"}').replace(
        'set: {values: {n: "n + 1"}}', 'set: {values: {n: "n + 1", s: "pad * (300 + n % 7)"}}')  # ~3 KB a tick
    run = Recorded(big, path, max_mb=0.15)
    run.tick(400)
    rec = run.close()
    assert run.store.rotations >= 1 and run.store.dropped == 0
    assert os.path.getsize(path) < 0.15e6 and os.path.getsize(path + ".1") < 0.15e6 * 0.75
    # the new file starts mid-run, from the state the old one ended with
    t0, t1 = rec.span()
    assert t0 > 100.1
    for t, snap in run.snapshots[::7]:
        if t0 <= t:
            doc = rec.state_at(t)
            assert flat(doc["root"]) == flat(snap["root"]) and doc["blackboard"] == snap["blackboard"]
    rec.close()
    older = Recording.open(path + ".1")
    assert older.span()[1] <= t0  # the new file goes on from the last step of the old one
    older.close()


def test_a_full_queue_drops_counts_and_resynchronises_without_blocking(tmp_path):
    path = str(tmp_path / "q.btrec")
    run = Recorded(BUSY, path, pace=False, queue_size=4)
    run.tick(2)
    time.sleep(0.7)  # a commit: the next write needs the file's lock again
    blocker = sqlite3.connect(path, timeout=5, check_same_thread=False)
    blocker.execute("BEGIN EXCLUSIVE")  # the writer thread now waits for the file
    release = threading.Timer(1.5, blocker.rollback)
    release.start()
    worst = 0.0
    ticks = 0
    while release.is_alive() and ticks < 3000:  # while the writer waits for the file
        started = time.perf_counter()
        run.tick()
        worst = max(worst, time.perf_counter() - started)
        ticks += 1
    release.join()
    assert run.store.dropped > 10
    assert worst < 0.5  # no tick waited for the writer (held up 1.5 s), even on a busy machine
    run.tick(5)
    rec = run.close()
    blocker.close()
    dropped = rec.notes("dropped")
    assert dropped and sum(v for _t, _k, v in dropped) == run.store.dropped
    t, snap = run.snapshots[-1]
    assert flat(rec.state_at(t)["root"]) == flat(snap["root"])
    assert rec.state_at(t)["blackboard"] == snap["blackboard"]
    out = io.StringIO()
    from bt_ros.recording.cli import cmd_log

    cmd_log(path, out)
    assert f"warning: {run.store.dropped} step(s) were dropped" in out.getvalue()
    rec.close()


def test_what_is_not_a_recording_is_refused_clearly(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        Recording.open(str(tmp_path / "missing"))
    with pytest.raises(RecordingError, match="not a regular file"):
        Recording.open(str(tmp_path))
    text = tmp_path / "notes.txt"
    text.write_text("secret content\n" * 100)
    with pytest.raises(RecordingError, match="not a bt_ros recording") as err:
        Recording.open(str(text))
    assert "secret" not in str(err.value)
    other = tmp_path / "other.db"
    db = sqlite3.connect(str(other))
    db.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    db.commit()
    db.close()
    with pytest.raises(RecordingError, match="without format"):
        Recording.open(str(other))


def test_a_file_that_cannot_be_a_recording_is_refused_before_writing(tmp_path):
    assert "does not exist" in check_path(str(tmp_path / "no" / "such" / "dir.btrec"))
    assert "not a regular file" in check_path(str(tmp_path))
    assert "not a regular file" in check_path("/dev/null")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert "not a regular file" in check_path(str(fifo))
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    assert "not a bt_ros recording; not overwriting" in check_path(str(precious))
    link = tmp_path / "link.btrec"
    link.symlink_to(tmp_path / "elsewhere.btrec")
    assert "symbolic link" in check_path(str(link))
    with pytest.raises(StoreError, match="not overwriting"):
        Store(str(precious))
    assert precious.read_text() == "keep me"
    assert check_path(str(tmp_path / "new.btrec")) is None


def test_a_new_recording_keeps_the_previous_one(tmp_path):
    path = str(tmp_path / "again.btrec")
    for _ in range(2):
        run = Recorded(CHAIN, path)
        run.tick(2)
        run.close().close()
    assert Recording.open(path + ".1").runs()[0].tree_file == "t.yaml"


def test_blackboard_values_are_recorded_bounded(tmp_path):
    text = """
    blackboard: {s: "x"}
    root:
      repeat:
        count: 14
        child: {set: {values: {s: "s + s"}}}
    """
    run = Recorded(text, str(tmp_path / "bb.btrec"))
    run.tick(14)
    rec = run.close()
    value = rec.state_at(rec.span()[1])["blackboard"]["s"]
    assert len(run.tree.blackboard["s"]) == 2 ** 14
    assert value.startswith('"xxxx') and value.endswith("characters)") and len(value) < 4200
    assert rec.state_at(run.snapshots[2][0])["blackboard"] == {"s": "x" * 8}
    rec.close()


def test_log_replay_and_watch_replay_commands(tmp_path, capsys):
    path = str(tmp_path / "cmd.btrec")
    run = Recorded(MIXED, path)
    run.tick(200, stop_when_done=True)
    run.close().close()
    assert bt_ros_main(["log", path]) == 0
    out = capsys.readouterr().out
    assert "loaded t.yaml" in out and "SUCCESS" in out
    flaky = run.tree.by_path["robot[work]/again/body/retry_1/fallback/flaky"]
    assert flaky.path in out.split("failed leaves:")[1].split("action durations")[0]
    assert "robot[work]/again/body/both/w1: 0.200 / 0.200 / 0.200" in out
    assert "robot: work -> charge (when robot/battery_low succeeded)" in out
    mid = run.snapshots[len(run.snapshots) // 2]
    assert bt_ros_main(["replay", path, "--at", str(mid[0] - 100.0)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"replay of {path} at +")
    assert f"ROS time {mid[0]:.3f}" in out
    assert bt_ros_main(["replay", path, "--at", str(mid[0]), "--absolute", "--json"]) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert flat(doc["root"]) == flat(mid[1]["root"])
    out_stream = io.StringIO()
    assert watch_replay(path, speed=20.0, out=out_stream, live=False) == 0
    text = out_stream.getvalue()
    assert text.count(f"replay {path} at +") > 3  # one frame per change, played to the end
    last = text.rsplit(f"replay {path} at +", 2)[-2]
    assert "/test  SUCCESS" in last and "last run: SUCCESS" in last
    assert bt_ros_main(["replay", str(tmp_path / "nothing"), "--at", "0"]) == 1
    assert "bt_ros replay: " in capsys.readouterr().err


def test_watch_replay_on_a_terminal_steps_with_keys(tmp_path):
    import pty
    import select
    import subprocess
    import sys

    text = """
    root:
      retry:
        attempts: 3
        child: {status_queue: {name: try, queue: [RUNNING, FAILURE, RUNNING, FAILURE, RUNNING, SUCCESS]}}
    """
    path = str(tmp_path / "keys.btrec")
    run = Recorded(text, path)
    run.tick(6)
    run.close().close()
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "bt_ros.cli", "watch", "--replay", path, "--speed", "0.01"],
                            stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    seen = b""

    def until(what: bytes, timeout: float = 10.0) -> None:
        nonlocal seen
        deadline = time.monotonic() + timeout
        while what not in seen and time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                try:
                    seen += os.read(master, 65536)
                except OSError:
                    break
        assert what in seen, seen[-2000:]

    try:
        until(b"[space] play/pause")
        os.write(master, b" ")  # pause
        until(b"paused")
        seen = b""
        os.write(master, b"f")  # the first FAILURE
        until(b"retry/try: RUNNING -> FAILURE (scripted FAILURE")
        seen = b""
        os.write(master, b"f")  # the second one, two ticks later
        until(b"retry/try: RUNNING -> FAILURE (scripted FAILURE (tick 4))")
        assert b"+0.400 s of 0.6 s" in seen
        os.write(master, b"q")
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        os.close(master)


def test_a_writer_that_fails_stops_the_capture_and_the_tree_runs_on(tmp_path):
    path = str(tmp_path / "gone.btrec")
    big = BUSY.replace("blackboard: {n: 0}", 'blackboard: {n: 0, s: "", pad: "abcdefghij"}').replace(
        'set: {values: {n: "n + 1"}}', 'set: {values: {n: "n + 1", s: "pad * (300 + n % 7)"}}')
    run = Recorded(big, path, max_mb=0.15)
    os.mkdir(path + ".1")  # the first rotation cannot move the file there: the writer fails
    deadline = time.monotonic() + 10
    while not run.store.failed and time.monotonic() < deadline:
        run.tick()
    assert "IsADirectoryError" in run.store.failed or "Errno" in run.store.failed, run.store.failed
    run.tick(3)
    assert "tick" not in run.tree.root.__dict__  # the shadows are gone: nothing is paid any more
    assert run.recorder.tree is None
    run.recorder.close()


def test_an_age_limit_rotates_by_ros_time(tmp_path):
    path = str(tmp_path / "age.btrec")
    run = Recorded(CHAIN, path, max_age_s=1.0)
    for _ in range(30):  # 3 s of ROS time, in the writer's commits
        run.tick()
        time.sleep(0.03)
    rec = run.close()
    assert run.store.rotations >= 1
    t0, t1 = rec.span()
    assert t1 - t0 <= 1.0 + 0.6  # the newest file: at most the limit plus one commit's worth
    with Recording.open(path + ".1") as older:
        assert older.span()[1] <= t0
    assert flat(rec.state_at(t1)["root"]) == flat(run.snapshots[-1][1]["root"])
    rec.close()
