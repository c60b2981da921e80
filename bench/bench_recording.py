"""What recording (bt_executor's record_file) costs, and how fast a recording seeks.

What it measures
    1. tick: the time of one tick with and without the recorder, in one process, on the
       1000-node trees of bench_ticks.py (flat, selfail, balanced) and of
       bench_executor.py (repeat, reactive; their ``action`` leaf, a ROS publisher, is an
       ``always_success`` here), plus a 4-node repeat tree. Two copies of each tree are
       loaded; every 10 ms (100 Hz, as the executor would) the plain copy is ticked, then
       the recorded copy is ticked and handed to the recorder (``Recorder.ticked``, what
       the executor's observer call does), each timed with perf_counter. The recorder's
       writer thread runs meanwhile, as in the executor, so its share of the GIL shows.
       Reported: median and p90 tick time of each copy, and the extra in %.
    2. executor: bt_executor as a subprocess at 100 Hz on the bench_executor.py 1000-node
       repeat tree and the 4-node tree, with and without ``record_file``; CPU of the
       whole process (all threads: the writer included) over a window after a warm-up,
       from /proc/<pid>/stat, and the recording's size, scaled to an hour.
    3. seek: a recording of one hour (``--quick``: ten minutes) at 100 Hz, written by the
       real Recorder and Store from a tree ticked on a manual clock (the producer waits
       when the queue is half full, so nothing is dropped): the 4-node tree and a
       34-node tree shaped like the demo (state machine, reactive fallback, repeat,
       retry, parallel, timeout). Reported: file size, Recording.open, state_at at 50
       random moments (median, max), transitions of a 1-s window, next FAILURE, the
       200-bucket root strip.

Run (from the repository root):
    python bench/bench_recording.py            # all three, ~4 min on the 2-core dev VM
    python bench/bench_recording.py --quick    # shorter windows, ten-minute recordings
    python bench/bench_recording.py --parts tick,seek
"""
from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ticks import make_spec, to_yaml  # noqa: E402
from bench_trees import PURE_TICK_LEAF, generated_tree  # noqa: E402

from bt_ros import ManualClock, load_string  # noqa: E402
from bt_ros.recording import Recording  # noqa: E402
from bt_ros.recording.recorder import Recorder  # noqa: E402
from bt_ros.recording.store import Store  # noqa: E402

from machine import cpu_model  # noqa: E402

FOUR = """
root:
  repeat:
    count: -1
    child:
      sequence:
        - always_success: {}
        - wait: {seconds: 0.05}
"""

DEMO_LIKE = """
blackboard: {n: 0, low: false, goal: 3}
root:
  state_machine:
    name: robot
    initial: work
    states:
      work:
        reactive_fallback:
          name: mission
          children:
            - check: {name: done, expr: "n >= 1000000"}
            - repeat:
                name: next_object
                count: -1
                child:
                  sequence:
                    name: pick
                    children:
                      - set: {name: count, values: {n: "n + 1", low: "n % 7 == 6"}}
                      - wait: {name: move_to_object, seconds: 0.3}
                      - retry:
                          name: ensure_pregrasp
                          attempts: 3
                          child:
                            fallback:
                              name: pregrasp
                              children:
                                - check: {name: in_pose, expr: "n % 2 == 0"}
                                - sequence:
                                    name: correct
                                    children:
                                      - wait: {name: approach_again, seconds: 0.2}
                                      - check: {name: recheck, expr: "n % 3 != 0"}
                      - parallel:
                          name: carry
                          success_threshold: 2
                          children:
                            - wait: {name: move_home, seconds: 0.3}
                            - timeout:
                                seconds: 5
                                child: {wait: {name: hold, seconds: 0.1}}
                      - always_success: {name: open_gripper}
      charging:
        sequence:
          - wait: {name: dock, seconds: 0.5}
          - wait: {name: charge, seconds: 1.0}
          - set: {name: charged, values: {low: "false"}}
    transitions:
      - {from: work, to: charging, when: {check: {name: battery_low, expr: "low"}}}
      - {from: charging, to: work, on: SUCCESS}
"""


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


# -- 1. tick cost -----------------------------------------------------------------
def part_tick(ticks: int, tmp: str) -> list[dict]:
    trees = [(f"{shape} 1000", to_yaml(make_spec(shape, 1000))) for shape in ("flat", "selfail", "balanced")]
    trees += [(f"{shape} 1000 (bench_executor)", generated_tree(1000, shape, PURE_TICK_LEAF))
        for shape in ("repeat", "reactive")]
    trees.append(("4-node repeat", FOUR))
    rows = []
    for label, text in trees:
        plain = load_string(text)
        recorded = load_string(text)
        clock = ManualClock()
        recorded.bind(clock=clock)
        plain.bind(clock=clock)
        path = os.path.join(tmp, "tick.btrec")
        for p in (path, path + ".1"):
            if os.path.exists(p):
                os.remove(p)
        store = Store(path, max_mb=1000.0)
        recorder = Recorder(store, clock)
        recorder.tree_installed(recorded, "bench.yaml")
        a: list[float] = []
        b: list[float] = []
        next_at = time.monotonic()
        for i in range(ticks):
            clock.advance(0.01)
            t0 = time.perf_counter()
            s = plain.tick()
            t1 = time.perf_counter()
            s = recorded.tick()
            recorder.ticked(recorded, s)
            t2 = time.perf_counter()
            if i >= ticks // 10:  # the first tenth warms up
                a.append(t1 - t0)
                b.append(t2 - t1)
            next_at += 0.01
            time.sleep(max(0.0, next_at - time.monotonic()))
        recorder.close()
        row = {"tree": label, "nodes": len(plain.nodes), "plain_us": statistics.median(a) * 1e6,
               "recorded_us": statistics.median(b) * 1e6, "plain_p90": pct(a, 0.9) * 1e6,
               "recorded_p90": pct(b, 0.9) * 1e6, "dropped": store.dropped}
        row["extra_pct"] = (row["recorded_us"] / row["plain_us"] - 1) * 100
        log(f"tick {label}: {row['plain_us']:.1f} -> {row['recorded_us']:.1f} us ({row['extra_pct']:+.0f} %)")
        rows.append(row)
    return rows


# -- 2. the executor --------------------------------------------------------------
def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        text = f.read()
    fields = text[text.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def part_executor(warmup: float, window: float, tmp: str) -> list[dict]:
    exe = shutil.which("bt_executor") or str(Path(sys.executable).with_name("bt_executor"))
    env = os.environ.copy()
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    rows = []
    for label, text in (("repeat 1000", generated_tree(1000, "repeat")), ("4-node repeat", FOUR)):
        tree = os.path.join(tmp, "executor.yaml")
        Path(tree).write_text(textwrap.dedent(text), encoding="utf-8")
        for recording in (False, True, False, True):
            record = os.path.join(tmp, "executor.btrec")
            for p in (record, record + ".1"):
                if os.path.exists(p):
                    os.remove(p)
            args = [exe, "--ros-args", "-r", f"__ns:=/bt_bench_rec_{os.getpid()}", "-p", f"tree_file:={tree}",
                    "-p", "tick_rate_hz:=100.0"]
            if recording:
                args += ["-p", f"record_file:={record}"]
            with open(os.path.join(tmp, "executor.log"), "w") as out:
                proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
                try:
                    time.sleep(warmup)
                    if proc.poll() is not None:
                        raise RuntimeError(f"bt_executor exited: {Path(out.name).read_text()[-2000:]}")
                    c0, w0 = cpu_seconds(proc.pid), time.monotonic()
                    s0 = os.path.getsize(record) if recording and os.path.exists(record) else 0
                    time.sleep(window)
                    c1, w1 = cpu_seconds(proc.pid), time.monotonic()
                    s1 = os.path.getsize(record) if recording and os.path.exists(record) else 0
                finally:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(timeout=15)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait(timeout=5)
            row = {"tree": label, "recording": recording, "cpu_pct": (c1 - c0) / (w1 - w0) * 100,
                   "mb_per_hour": (s1 - s0) / 1e6 / (w1 - w0) * 3600 if recording else 0.0}
            log(f"executor {label} record={recording}: {row['cpu_pct']:.1f} % CPU")
            rows.append(row)
    return rows


# -- 3. seeking -------------------------------------------------------------------
def make_recording(text: str, seconds: float, path: str) -> tuple[float, int]:
    tree = load_string(textwrap.dedent(text))
    clock = ManualClock(1000.0)
    tree.bind(clock=clock)
    store = Store(path, max_mb=10_000.0)
    recorder = Recorder(store, clock)
    recorder.tree_installed(tree, "bench.yaml")
    started = time.monotonic()
    n = int(seconds * 100)
    for _ in range(n):
        clock.advance(0.01)
        status = tree.tick()
        recorder.ticked(tree, status)
        while len(store.queue) > 1000:
            time.sleep(0.001)
    recorder.close()
    assert store.dropped == 0
    return time.monotonic() - started, n


def part_seek(seconds: float, tmp: str) -> list[dict]:
    rows = []
    for label, text in (("4-node repeat", FOUR), ("34-node demo-like", DEMO_LIKE)):
        path = os.path.join(tmp, "seek.btrec")
        for p in (path, path + ".1"):
            if os.path.exists(p):
                os.remove(p)
        took, ticks = make_recording(text, seconds, path)
        t_open = time.perf_counter()
        rec = Recording.open(path)
        t0, t1 = rec.span()
        opened = time.perf_counter() - t_open
        rng = random.Random(1)
        seeks = []
        for _ in range(50):
            at = rng.uniform(t0, t1)
            s = time.perf_counter()
            doc = rec.state_at(at)
            seeks.append(time.perf_counter() - s)
            assert doc.get("root")
        at = rng.uniform(t0, t1 - 2)
        s = time.perf_counter()
        window = rec.transitions(at, at + 1.0)
        window_s = time.perf_counter() - s
        s = time.perf_counter()
        rec.next_transition(at, "FAILURE")
        next_s = time.perf_counter() - s
        s = time.perf_counter()
        rec.root_strip(200)
        strip_s = time.perf_counter() - s
        rec.close()
        size = os.path.getsize(path)
        row = {"tree": label, "seconds": seconds, "ticks": ticks, "write_s": took, "mb": size / 1e6,
               "mb_per_hour": size / 1e6 / seconds * 3600, "open_ms": opened * 1e3,
               "seek_median_ms": statistics.median(seeks) * 1e3, "seek_max_ms": max(seeks) * 1e3,
               "window_ms": window_s * 1e3, "window_transitions": len(window), "next_failure_ms": next_s * 1e3,
               "strip_ms": strip_s * 1e3}
        log(f"seek {label}: {row['mb']:.1f} MB, open {row['open_ms']:.1f} ms, state_at median "
            f"{row['seek_median_ms']:.1f} / max {row['seek_max_ms']:.1f} ms")
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--parts", default="tick,executor,seek")
    args = parser.parse_args(argv)
    parts = set(args.parts.split(","))
    tmp = tempfile.mkdtemp(prefix="bt_ros_bench_rec_")
    out: list[str] = [f"Python {sys.version.split()[0]} | CPU: {cpu_model()} | {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"]
    try:
        if "tick" in parts:
            rows = part_tick(300 if args.quick else 1000, tmp)
            out += ["", "| tree | nodes | plain tick µs (p50 / p90) | recorded tick µs (p50 / p90) | extra (p50) | "
                    "extra µs per node |", "|---|---|---|---|---|---|"]
            out += [f"| {r['tree']} | {r['nodes']} | {r['plain_us']:.1f} / {r['plain_p90']:.1f} | "
                    f"{r['recorded_us']:.1f} / {r['recorded_p90']:.1f} | {r['extra_pct']:+.0f} % | "
                    f"{(r['recorded_us'] - r['plain_us']) / r['nodes']:.2f} |" for r in rows]
        if "executor" in parts:
            rows = part_executor(3.0, 4.0 if args.quick else 8.0, tmp)
            out += ["", "| tree (bt_executor, 100 Hz) | CPU % without | CPU % with record_file | MB per hour |",
                    "|---|---|---|---|"]
            for label in dict.fromkeys(r["tree"] for r in rows):
                off = [r["cpu_pct"] for r in rows if r["tree"] == label and not r["recording"]]
                on = [r for r in rows if r["tree"] == label and r["recording"]]
                with_cpu = " / ".join(f"{r['cpu_pct']:.1f}" for r in on)
                out.append(f"| {label} | {' / '.join(f'{x:.1f}' for x in off)} | {with_cpu} | "
                           f"{statistics.mean(r['mb_per_hour'] for r in on):.1f} |")
        if "seek" in parts:
            rows = part_seek(600.0 if args.quick else 3600.0, tmp)
            out += ["", "| tree | recorded | file MB (per hour) | open ms | state_at ms median / max | "
                    "1-s window ms (transitions) | next FAILURE ms | root strip ms |", "|---|---|---|---|---|---|---|---|"]
            out += [f"| {r['tree']} | {r['seconds']:.0f} s at 100 Hz | {r['mb']:.1f} ({r['mb_per_hour']:.1f}) | "
                    f"{r['open_ms']:.1f} | {r['seek_median_ms']:.1f} / {r['seek_max_ms']:.1f} | "
                    f"{r['window_ms']:.1f} ({r['window_transitions']}) | {r['next_failure_ms']:.1f} | "
                    f"{r['strip_ms']:.1f} |" for r in rows]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
