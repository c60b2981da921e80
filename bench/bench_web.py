"""How soon a change in a running executor shows in ``bt_ros web``'s page.

One real ``bt_executor`` (subprocess) runs a tree whose first leaf is a condition on a
``std_msgs/Int32`` topic; this script publishes a new value N times, each flipping the
condition, and headless Chromium (Debian's, driven by Playwright) notes when the node's
status changed in the page's DOM (a MutationObserver). Per change it prints three
times, from the publish (the clocks are one machine's): to the web server receiving the
executor's ``~/tree`` snapshot, to the DOM change, and the part in between (SSE, JSON,
drawing). There is no peer to compare with (Groot2's live view is closed source): the
``--period`` option shows what ``tree_topic_period`` costs.

    python bench/bench_web.py                 # 40 changes, tree_topic_period 0.05 (the default)
    python bench/bench_web.py --period 0 --changes 100
"""
from __future__ import annotations

import argparse
import os
import random
import re
import select
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from machine import cpu_model  # noqa: E402

TREE = """root:
  reactive_fallback:
    name: gatekeeper
    children:
      - condition: {name: gate, topic: gate, type: std_msgs/msg/Int32, expr: "msg.data % 2 == 1"}
      - wait: {name: hold, seconds: 1000000}
"""
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]
OBSERVE = """() => { window.flips = [];
  new MutationObserver(records => { for (const r of records) {
    const g = r.target;
    if (g.dataset.path === 'gatekeeper/gate' && r.oldValue !== g.dataset.status) {
      const last = window.btView.updates[window.btView.updates.length - 1];
      window.flips.push({at: Date.now(), status: g.dataset.status, received_at: last ? last.received_at : null});
    } } }).observe(document.getElementById('nodes'),
      {subtree: true, attributes: true, attributeFilter: ['data-status'], attributeOldValue: true}); }"""


def tool(name: str) -> str:
    return shutil.which(name) or os.path.join(os.path.dirname(sys.executable), name)


def wait(page, script: str, timeout: float):
    """The script's first true value, polled every 5 ms."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = page.evaluate(script)
        if value:
            return value
        time.sleep(0.005)
    raise TimeoutError(f"not true within {timeout} s: {script}")


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--changes", type=int, default=40)
    ap.add_argument("--period", type=float, default=0.05, help="the executor's tree_topic_period (default 0.05)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(60 + os.getpid() % 30)
    if not os.path.exists(args.chromium):
        print("no Chromium: apt-get install -y chromium", file=sys.stderr)
        return 2
    import rclpy
    from playwright.sync_api import sync_playwright
    from std_msgs.msg import Int32

    tmp = tempfile.mkdtemp(prefix="bt_ros_bench_web_")
    tree = os.path.join(tmp, "gate.yaml")
    with open(tree, "w") as f:
        f.write(TREE)
    procs = [subprocess.Popen([tool("bt_executor"), "--ros-args", "-r", "__node:=bench_gate", "-p", f"tree_file:={tree}",
                               "-p", "on_finish:=restart", "-p", f"tree_topic_period:={args.period}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)]
    web = subprocess.Popen([tool("bt_ros"), "web", "--port", "0", "/bench_gate"], stdout=subprocess.PIPE, text=True)
    procs.append(web)
    rclpy.init()
    node = rclpy.create_node("bench_web_probe")
    pub = node.create_publisher(Int32, "gate", 10)
    try:
        ready, _, _ = select.select([web.stdout], [], [], 20)
        url = re.search(r"http://127\.0\.0\.1:\d+/", web.stdout.readline() if ready else "")
        assert url, "bt_ros web did not start"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=FLAGS)
            page = browser.new_page()
            page.goto(url.group(0) + "?executor=/bench_gate")
            # (polled from here: the page's CSP forbids the eval that wait_for_function would need)
            wait(page, "document.querySelector(\"#nodes g.node[data-path='gatekeeper/hold']\")"
                       "?.dataset.status === 'RUNNING'", 30)
            page.evaluate(OBSERVE)
            total, to_server = [], []
            for i in range(1, args.changes + 1):
                end = time.monotonic() + random.uniform(0.12, 0.35)  # not in step with the 10 Hz ticks
                while time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=0.01)
                before = page.evaluate("window.flips.length")
                sent = time.time() * 1000.0
                pub.publish(Int32(data=i))
                want = "SUCCESS" if i % 2 else "FAILURE"
                flip = wait(page, f"window.flips.slice({before}).find(f => f.status === '{want}')", 10)
                total.append(flip["at"] - sent)
                to_server.append(flip["received_at"] - sent)
            browser.close()
        page_part = [t - s for t, s in zip(total, to_server)]
        print(f"bt_ros web update latency, {args.changes} changes, tree_topic_period {args.period:g} s, "
              f"CPU {cpu_model()}, load {os.getloadavg()[0]:.1f}")
        print("| from the publish to | median ms | p90 ms | max ms |\n|---|---|---|---|")
        for label, values in (("web server has the snapshot", to_server), ("the DOM changed", total),
                              ("(server -> DOM: SSE, JSON, drawing)", page_part)):
            print(f"| {label} | {statistics.median(values):.0f} | {pct(values, 0.9):.0f} | {max(values):.0f} |")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
