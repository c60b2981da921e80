"""What the Groot2 publisher (bt_executor's groot2_port) costs, against BT.CPP's own.

What it measures
    1. tick: the time of one tick of a 1000-node tree (a Sequence of 999 AlwaysSuccess,
       loaded from BT.CPP XML; and the same with a long Sleep last, so the tree stays
       RUNNING) with and without the Groot2 observer (``Groot2Server.ticked``), first
       with no client (the buffer is not kept up to date), then with a STATUS request
       before each tick (the buffer is rebuilt after each tick: a walk of the tree).
       Two copies of each tree, ticked alternately; median of each, and the extra.
    2. request: the round trip of STATUS and FULLTREE requests from a ZeroMQ REQ client
       on loopback, to bt_ros's Groot2Server and to BehaviorTree.CPP's Groot2Publisher
       (behaviortreepy) for the same tree; median of 300 each, and the ratio.

Run (from the repository root):  python bench/bench_groot2.py [--ticks 300]
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import struct
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from bt_ros import load_file  # noqa: E402
from bt_ros.ros.groot2 import Groot2Server  # noqa: E402


def tree_text(running: bool) -> str:
    leaves = "".join("<AlwaysSuccess/>" for _ in range(998 if running else 999))
    last = '<Sleep msec="600000"/>' if running else ""
    return (f'<root BTCPP_format="4" main_tree_to_execute="MainTree"><BehaviorTree ID="MainTree">'
            f"<Sequence>{leaves}{last}</Sequence></BehaviorTree></root>")


def free_port() -> int:
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket() as s:
                s.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue


def load(text: str, tmp: str):
    path = os.path.join(tmp, "tree.xml")
    with open(path, "w") as f:
        f.write(text)
    tree = load_file(path)
    tree.bind()
    return tree


def bench_tick(tmp: str, ticks: int) -> None:
    status_request = [struct.pack("<BBI", 2, ord("S"), 1)]
    for running in (False, True):
        plain, observed = load(tree_text(running), tmp), load(tree_text(running), tmp)
        server = Groot2Server(free_port())
        server.tree_installed(observed, "tree.xml")
        for attached in (False, True):
            a, b = [], []
            for _ in range(ticks):
                if attached:  # a STATUS request as Groot2 sends them (no sockets: the reply only)
                    server.answer(status_request)
                t0 = time.perf_counter()
                plain.tick()
                t1 = time.perf_counter()
                server.ticked(observed, observed.tick())
                t2 = time.perf_counter()
                a.append(t1 - t0)
                b.append(t2 - t1)
            ma, mb = statistics.median(a), statistics.median(b)
            name = ("RUNNING at the end" if running else "SUCCESS each tick") + (
                ", Groot2 attached" if attached else ", no client")
            print(f"tick  1000 nodes, {name:38s} plain {ma * 1e6:6.0f} us   observed {mb * 1e6:6.0f} us   "
                  f"extra {mb - ma:+.6f} s ({100 * (mb - ma) / ma:.0f} %)")
        server.close()


def round_trips(port: int, letter: str, n: int) -> float:
    import zmq

    ctx = zmq.Context()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RCVTIMEO, 3000)
    sock.connect(f"tcp://127.0.0.1:{port}")
    times = []
    try:
        for i in range(n):
            t0 = time.perf_counter()
            sock.send(struct.pack("<BBI", 2, ord(letter), i))
            sock.recv_multipart()
            times.append(time.perf_counter() - t0)
    finally:
        sock.close()
        ctx.term()
    return statistics.median(times)


def bench_request(tmp: str, n: int) -> None:
    try:
        import behaviortreepy as bt
    except ImportError:
        print("request: behaviortreepy is not installed; skipped")
        return
    text = tree_text(True)
    ref_tree = bt.BehaviorTreeFactory().create_tree_from_text(text)
    ref_tree.tick_once()
    ref_port = free_port()
    ref = bt.Groot2Publisher(ref_tree, ref_port)
    ours_tree = load(text, tmp)
    ours = Groot2Server(free_port())
    ours.tree_installed(ours_tree, "tree.xml")
    ours.ticked(ours_tree, ours_tree.tick())
    try:
        for letter, what in (("S", "STATUS"), ("T", "FULLTREE")):
            r, o = round_trips(ref_port, letter, n), round_trips(ours.port, letter, n)
            print(f"request {what:9s} BT.CPP {r * 1e6:6.0f} us   bt_ros {o * 1e6:6.0f} us   ratio {o / r:4.2f}")
    finally:
        ours.close()
        del ref


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bench_tick(tmp, args.ticks)
        bench_request(tmp, 300)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
