"""A node's periodic callback: an alarm of the LeanExecutor the node spins on, else an
rclpy timer.

Why: at 100 Hz the tick timer is the executor's busiest entity. An rcl timer is a
handle in every wait, checked, called and reset in Python after each wake-up; an alarm
of :class:`bt_ros.ros.spin.LeanExecutor` is only the wait's timeout. Both keep the same
schedule (fixed phase, missed periods skipped). The alarm runs on the steady clock, so a
callback on ROS time uses one only while ROS time is the system clock (``use_sim_time``
false): with simulated time it is an rclpy timer on the node's clock, as before.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from bt_ros.ros.spin import Alarm, LeanExecutor


class Periodic:
    """``callback`` every ``period`` seconds; ``steady``: on the steady clock (else on
    the node's ROS clock, which may be simulated)."""

    def __init__(self, node: Any, period: float, callback: Callable[[], Any], steady: Any = None,
                 lean: LeanExecutor | None = None, sim: bool = False) -> None:
        self.node = node
        self.period = period
        self.callback = callback
        #: The steady rclpy Clock for the timer, or None for the node's own (ROS) clock.
        self.steady = steady
        self._lean = lean
        self._sim = sim
        self.timer: Any = None
        self.alarm: Alarm | None = None
        self._destroyed = False  # destroy() was called: no timer or alarm comes back
        self._place(first_in=None)

    @property
    def uses_alarm(self) -> bool:
        return self.alarm is not None

    def _wants_alarm(self) -> bool:
        return self._lean is not None and (self.steady is not None or not self._sim)

    def _place(self, first_in: float | None) -> None:
        """Be an alarm or a timer, as the executor and the clock allow; ``first_in``:
        seconds to the next call (keeps the phase when switching), None for a period."""
        if self._wants_alarm():
            if self.timer is not None:
                self.node.destroy_timer(self.timer)
                self.timer = None
            if self.alarm is None:
                assert self._lean is not None
                self.alarm = self._lean.add_alarm(self.period, self.callback, first_in)
            return
        self._cancel_alarm()
        if self.timer is None:
            # An rclpy timer starts a full period from now (its phase cannot be set).
            self.timer = self.node.create_timer(self.period, self.callback, clock=self.steady)

    def _cancel_alarm(self) -> None:
        """Drop the alarm (made by ``self._lean``: call before changing it)."""
        alarm, self.alarm = self.alarm, None
        if alarm is not None and self._lean is not None:
            self._lean.cancel_alarm(alarm)

    def _next_in(self) -> float | None:
        """Seconds to the next call as scheduled now (None when unknown)."""
        if self.timer is not None:
            try:
                left = self.timer.time_until_next_call()
            except Exception:  # noqa: BLE001 - a destroyed or cancelled timer: start afresh
                return None
            return None if left is None else max(0.0, left * 1e-9)
        return None

    def use(self, lean: LeanExecutor | None) -> None:
        """The node is now spun by ``lean`` (None: by another executor, or none)."""
        if self._destroyed:
            self._lean = lean  # for a restart()
            return
        if lean is self._lean:
            return
        first_in = self._next_in()
        self._cancel_alarm()
        self._lean = lean
        self._place(first_in)

    def set_sim(self, sim: bool) -> None:
        """``use_sim_time`` changed: a ROS-clock callback becomes an rclpy timer on the
        node's clock (it then follows /clock), or an alarm again."""
        if sim == self._sim:
            return
        self._sim = sim
        if self.steady is None and not self._destroyed:
            self._place(first_in=None)

    def restart(self, period: float) -> None:
        """A new period; the first call is one new period from now (as a new timer)."""
        self.destroy()
        self._destroyed = False
        self.period = period
        self._place(first_in=None)

    def destroy(self) -> None:
        self._destroyed = True
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None
        self._cancel_alarm()
