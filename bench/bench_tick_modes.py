"""The executor's tick modes compared inside one process, interleaved: CPU per tick.

Why: on a shared 2-core VM the CPU % of a subprocess moves by a point from one minute
to the next, more than the differences measured here. One ``BtExecutor`` on one
``LeanExecutor`` switches between two modes every ``--slice`` seconds, so both modes
see the same load; the figure is the median thread CPU (``time.thread_time_ns``) per
tick of each mode over its slices, with a subscriber to /tick and /diagnostics in a
child process (as the bench_executor driver has).

Modes:
    timer    the tick and status timers are rcl timers (as with executor:=single)
    alarm    they are LeanExecutor alarms (the default), services in every wait
    svc50    alarms, services waited on every 50 ms (what bt_executor runs)
    nosvc    alarms, services never waited on (the bound of the service_period idea)
    new      what bt_executor runs: LeanExecutor(service_period=SERVICE_PERIOD) of this checkout
    ok       new, spun by a loop that asks rclpy.ok() before every wait, as
             bt_ros.ros.process.spin_until_stopped (bt_executor's loop) does
    old      the same with the LeanExecutor of another checkout (``--compare ROOT``: its
             bt_ros/ros/spin.py, loaded beside this one); the node moves between the two
             executors at each switch, so both see the same load and the same node

Run (from the repository root; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is set here):
    python bench/bench_tick_modes.py --nodes 4 --seconds 24 timer alarm
    python bench/bench_tick_modes.py --nodes 4 alarm svc50
    python bench/bench_tick_modes.py --nodes 4 --compare /tmp/s5-old new old

``--bare`` replaces the BtExecutor by a node without services or publishers whose only
work is an empty 100 Hz alarm: the executor's own cost per wake-up (modes new, old, ok).
``--waits`` also prints, per mode, the rcl waits per tick and the entities in each (from
the executor's cached lists; old checkouts without ``fast_waits`` count every wait as rcl's).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, os.environ.get("BT_ROS_BENCH_ROOT") or str(ROOT))

MODES = ("timer", "alarm", "svc50", "nosvc", "new", "old", "ok")
SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import Empty
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("tick_modes_probe", namespace=sys.argv[1])
node.create_subscription(Empty, "tick", lambda m: None, 100)
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: None, 10)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.2)
"""


def load_spin(root: str) -> Any:
    """Another checkout's bt_ros/ros/spin.py as a module of its own (it imports only rclpy)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bt_ros_spin_compared", Path(root) / "bt_ros" / "ros" / "spin.py")
    assert spec is not None and spec.loader is not None, root
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Bare:
    """A node with nothing in it but an empty 100 Hz alarm on the LeanExecutor spinning it
    (``--bare``); ``state.stats.count`` counts the calls, as a BtExecutor's ticks."""

    def __init__(self, rclpy: Any, parameter: Any) -> None:
        import types

        self.node = rclpy.create_node(f"tick_modes_bare_{os.getpid()}", start_parameter_services=False,
                                      parameter_overrides=[parameter("start_type_description_service", value=False)])
        self.state = types.SimpleNamespace(stats=types.SimpleNamespace(count=0))
        self.node.on_lean_executor = self.on_lean_executor
        self.alarm: tuple[Any, Any] | None = None

    def tick(self) -> None:
        self.state.stats.count += 1

    def on_lean_executor(self, executor: Any) -> None:
        if self.alarm is not None:
            self.alarm[0].cancel_alarm(self.alarm[1])
            self.alarm = None
        if executor is not None:
            self.alarm = (executor, executor.add_alarm(0.01, self.tick))


class Modes:
    """Puts the node and executor in one mode (see the module docstring)."""

    def __init__(self, node: Any, executor: Any, others: dict[str, Any]) -> None:
        self.node, self.main = node, executor
        self.executor = executor
        #: mode -> the executor it runs on, for modes not on ``executor``
        self.others = others

    def apply(self, mode: str) -> None:
        wanted = self.others.get(mode, self.main)
        if wanted is not self.executor:
            self.executor.remove_node(self.node)
            wanted.add_node(self.node)
            self.executor = wanted
        ex = self.executor
        if mode in ("new", "old", "ok"):
            ex._service_period_ns = 50_000_000
            return
        self.node.on_lean_executor(None if mode == "timer" else ex)
        # nosvc: the services' next look is centuries away (the waits leave them out)
        ex._service_period_ns = {"svc50": 50_000_000, "nosvc": 1 << 62}.get(mode, 0)
        ex._next_service_ns = 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modes", nargs=2, choices=MODES)
    ap.add_argument("--nodes", type=int, default=4, help="size of bench_executor's repeat tree (4)")
    ap.add_argument("--seconds", type=float, default=24.0, help="measured seconds in all (24)")
    ap.add_argument("--slice", type=float, default=0.5, help="seconds per mode before switching (0.5)")
    ap.add_argument("--domain", type=int, default=60 + os.getpid() % 30, help="ROS_DOMAIN_ID")
    ap.add_argument("--compare", metavar="ROOT", help="checkout whose LeanExecutor runs the 'old' mode")
    ap.add_argument("--waits", action="store_true", help="also print the waits per tick and their entities")
    ap.add_argument("--bare", action="store_true", help="an empty alarm instead of a BtExecutor (new, old, ok)")
    args = ap.parse_args(argv)
    if "old" in args.modes and not args.compare:
        ap.error("mode 'old' needs --compare ROOT")
    if args.bare and not set(args.modes) <= {"new", "old", "ok"}:
        ap.error("--bare runs the modes new, old and ok only")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)

    import rclpy
    from bench_executor import generated_tree
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from bt_ros.ros.executor import BtExecutor
    from bt_ros.ros.spin import LeanExecutor

    tree = Path(tempfile.mkdtemp(prefix="bt_ros_tick_modes_")) / "tree.yaml"
    tree.write_text(generated_tree(args.nodes, "repeat"), encoding="utf-8")
    namespace = f"/bt_tick_modes_{os.getpid()}"
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    bare = Bare(rclpy, Parameter) if args.bare else None
    node: Any = bare.node if bare is not None else BtExecutor(namespace=namespace, parameter_overrides=[
        Parameter("tree_file", value=str(tree)), Parameter("tick_rate_hz", value=100.0)])
    counted: Any = bare if bare is not None else node
    executor = LeanExecutor()
    others: dict[str, Any] = {}
    if "old" in args.modes:
        others["old"] = load_spin(args.compare).LeanExecutor()
    executor.add_node(node)
    probe = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, namespace, str(args.seconds * 1.2 + 10)])
    modes = Modes(node, executor, others)

    def spin(seconds: float, mode: str = "") -> int:
        """Spin the mode's executor; the number of waits (spin_once calls)."""
        end = time.monotonic() + seconds
        ex, n = modes.executor, 0
        if mode == "ok":
            while rclpy.ok() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.2)
                n += 1
            return n
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.2)
            n += 1
        return n

    def counts() -> tuple[int, int, int]:
        ex = modes.executor
        return counted.state.stats.count, ex.service_waits, getattr(ex, "fast_waits", 0)

    per_tick: dict[str, list[float]] = {m: [] for m in args.modes}
    ticks: dict[str, int] = {m: 0 for m in args.modes}
    waits: dict[str, list[int]] = {m: [0, 0, 0] for m in args.modes}  # all, with services, fast
    contents: dict[str, str] = {}
    try:
        spin(3.0)  # discovery and warm-up
        for k in range(max(2, round(args.seconds / args.slice))):
            mode = args.modes[k % 2]
            modes.apply(mode)
            spin(0.1)  # the switch itself is not measured
            ex = modes.executor
            before, cpu = counts(), time.thread_time_ns()
            calls = spin(args.slice, mode)
            cpu = time.thread_time_ns() - cpu
            after = counts()
            done = after[0] - before[0]
            per_tick[mode].append(cpu / max(done, 1) / 1e3)
            ticks[mode] += done
            waits[mode][0] += calls
            waits[mode][1] += after[1] - before[1]
            waits[mode][2] += after[2] - before[2]
            if mode not in contents:
                contents[mode] = describe(ex)
    finally:
        probe.kill()
        probe.wait(timeout=5)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        for other in others.values():
            other.shutdown(timeout_sec=1.0)
        rclpy.shutdown()
    expected = 100.0 * args.slice * len(per_tick[args.modes[0]])
    print(f"| mode | CPU µs per tick, median (min) of {len(per_tick[args.modes[0]])} slices of {args.slice:g} s | "
          f"ticks / expected |")
    print("|---|---|---|")
    for mode in args.modes:
        values = per_tick[mode]
        print(f"| {mode} | {statistics.median(values):.1f} ({min(values):.1f}) | {ticks[mode]} / {expected:.0f} |")
    if args.waits:
        print("\n| mode | waits per tick | of them with the services | select on the wake-up file | entities held |")
        print("|---|---|---|---|---|")
        for mode in args.modes:
            n = max(ticks[mode], 1)
            print(f"| {mode} | {waits[mode][0] / n:.2f} | {waits[mode][1] / n:.2f} | {waits[mode][2] / n:.2f} | "
                  f"{contents.get(mode, '?')} |")
    return 0


def describe(ex: Any) -> str:
    """The entities in the executor's cached wait set, by kind."""
    parts = [f"{len(handles)} {add.__name__[4:]}" for add, handles in ex._adds]
    events = len(getattr(ex, "_events", ()))
    parts += [f"{len(ex._waitables)} waitables"] if ex._waitables else []
    parts += [f"{events} QoS event handlers (once a second)"] if events else []
    return ", ".join(parts) or "none"


if __name__ == "__main__":
    sys.exit(main())
