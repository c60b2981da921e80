"""process.spin_until_stopped: stops on a signal's request and on the context's shutdown.

It notices a shutdown through a flag the context's on_shutdown sets (not rclpy.ok() before
every wait), so these check that the flag is set from every way a context ends, and that
repeated spins do not pile callbacks up in the context. Each case runs in its own Python
process because spin_until_stopped watches the default context, as rclpy.ok() did.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("rclpy")

PRELUDE = """
import threading, time
import rclpy
from bt_ros.ros.process import StopOnSignal, spin_until_stopped
from bt_ros.ros.spin import LeanExecutor
from rclpy.executors import ExternalShutdownException


def spin(*args, **kwargs):
    try:  # a shutdown during a wait ends it as rclpy's spin does; one between waits, by the flag
        spin_until_stopped(*args, **kwargs)
    except ExternalShutdownException:
        pass
"""


def _run(body: str) -> str:
    code = PRELUDE + textwrap.dedent(body)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env=os.environ.copy())
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_a_shutdown_from_another_thread_ends_the_spin_within_one_period():
    out = _run("""
        rclpy.init()
        executor = LeanExecutor()
        threading.Timer(0.3, rclpy.shutdown).start()
        started = time.monotonic()
        spin(executor, StopOnSignal(), period=0.1)
        print(round(time.monotonic() - started, 2))
    """)
    assert 0.25 <= float(out) < 2.0, out


def test_a_context_already_down_does_not_spin_and_a_request_stops_it():
    out = _run("""
        rclpy.init()
        executor = LeanExecutor()
        stop = StopOnSignal()
        threading.Timer(0.2, lambda: setattr(stop, "requested", True)).start()
        started = time.monotonic()
        spin_until_stopped(executor, stop, period=0.05)
        print(round(time.monotonic() - started, 2))
        rclpy.shutdown()
        started = time.monotonic()
        spin_until_stopped(executor, StopOnSignal(), period=5.0)  # returns at once
        print(round(time.monotonic() - started, 2))
    """)
    requested, down = (float(x) for x in out.split())
    assert 0.15 <= requested < 2.0 and down < 1.0, out


def test_many_spins_leave_no_shutdown_callbacks_behind():
    out = _run("""
        rclpy.init()
        executor = LeanExecutor()
        context = rclpy.get_default_context()
        before = len(context._callbacks)
        for _ in range(200):
            stop = StopOnSignal()
            stop.requested = True
            spin_until_stopped(executor, stop, period=0.01)
        print(len(context._callbacks) - before)
        threading.Timer(0.2, rclpy.shutdown).start()
        spin(executor, StopOnSignal(), period=0.05)  # still ends on shutdown
        print("ended")
    """)
    grown, ended = out.split()
    assert int(grown) <= 1 and ended == "ended", out
