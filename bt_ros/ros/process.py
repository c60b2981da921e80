"""How bt_ros's ROS programs run: spin until SIGINT/SIGTERM, then clean up in order.

rclpy is initialised without its own signal handlers, so a signal does not shut the
context down under our feet: the program still has a working node to halt its tree
and send cancel requests with before it exits.
"""
from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

import rclpy


class StopOnSignal:
    """Context manager: ``stop.requested`` turns true on SIGINT or SIGTERM."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopOnSignal:
        for s in self.SIGNALS:
            self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def wants_help(argv: list[str]) -> bool:
    """``-h``/``--help`` before any ``--ros-args`` (ROS arguments never mean help)."""
    user = argv[1: argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in user)


class _ShutDown:
    """Set when its rclpy context shuts down (see spin_until_stopped)."""

    __slots__ = ("seen", "__weakref__")

    def __init__(self) -> None:
        self.seen = False

    def note(self) -> None:
        self.seen = True


def spin_until_stopped(executor: Any, stop: StopOnSignal, period: float = 0.2,
                       on_error: Callable[[Exception], None] | None = None) -> None:
    """Spin (waking at least every ``period`` s to notice a signal) until asked to stop.

    With ``on_error``, an exception a callback raised is handed to it and spinning goes
    on (one bad callback must not take a node with running goals down); without, it
    propagates.
    """
    context = rclpy.get_default_context()
    if not context.ok():
        return
    # A flag the context's shutdown sets, not rclpy.ok() before every wait: ok() takes a lock
    # and calls into C, about 12 us of CPU a wake-up right after a sleep (bench_tick_modes "ok").
    down = _ShutDown()
    context.on_shutdown(down.note)  # kept weakly by rclpy: gone with ``down``
    while not down.seen and not stop.requested:
        try:
            executor.spin_once(timeout_sec=period)
        except Exception as exc:
            if on_error is None:
                raise
            on_error(exc)


def close(executor: Any, node: Any) -> None:
    """Stop the executor, destroy the node, shut the node's rclpy context down (each step once)."""
    context = node.context  # the default one for the console scripts; tests give each node its own
    executor.shutdown(timeout_sec=2.0)
    node.destroy_node()
    if context.ok():
        rclpy.shutdown(context=context)
