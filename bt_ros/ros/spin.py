"""A single-threaded rclpy executor that keeps its wait set between wake-ups.

Why: rclpy's ``SingleThreadedExecutor`` (Jazzy) rebuilds its wait set from scratch on
every wake-up (Python walks every subscription, timer, service, client, QoS event
handler and action waitable of every node, enters each handle's context, counts
entities and creates a new ``rcl_wait_set_t`` and a one-shot timeout timer), and each
callback it runs triggers its own guard condition, so every callback costs a second,
empty wake-up with the same rebuild. A ``bt_executor`` ticking 4 nodes at 100 Hz spent
most of its CPU there (about 30 entities per wake-up, 200 wake-ups a second).

``LeanExecutor`` builds the entity lists and the wait set once and reuses them until
something changes: rclpy calls ``executor.wake()`` whenever a node of the executor
creates or destroys an entity, and ``add_node``/``remove_node``/``create_task`` trigger
its guard condition; either marks the cache stale. Each wake-up then only re-adds the
cached handles (rcl clears the ones that were not ready) and waits with the caller's
timeout, and the callbacks that are ready run directly, without a guard round trip.

Semantics kept from rclpy: callback groups (``beginning_execution``/``ending_execution``),
coroutine callbacks (one that awaits is finished as a task, its group held until then),
tasks and future done-callbacks (``create_task``), a callback's exception raised from
``spin_once``, the count of callbacks in progress that ``shutdown`` is meant to wait
on (rclpy 7.1's skips that wait). The cached handles stay entered (rclpy's in-use
count) until the next rebuild, so an entity destroyed by another thread is freed only
after the executor has stopped waiting on it.

Alarms (:meth:`LeanExecutor.add_alarm`): periodic callbacks the executor makes from its
own loop on the steady clock, with an rcl timer's schedule but no rcl timer. The wait's
timeout ends at the soonest alarm, so a tick loop at 100 Hz is one wait per tick with
no timer handle to add, check, call and reset (each wake-up after a 10 ms sleep runs
with cold caches, so every handle and Python call left out shows). A node opts in with
an ``on_lean_executor(executor_or_None)`` method, called by ``add_node``/``remove_node``.

A wait with nothing in it but the executor's own guard conditions (a tree without
subscriptions, clients or actions, between two looks at the services) is a ``select``
on a file the executor's guard makes readable whenever it is triggered
(:class:`_WakeGuard`): it ends for the same things an rcl wait would, at about half
the CPU of rcl's timed wait on this VM. Anything that may have work from outside the
process (subscription, timer, client, service when due, a node's guard condition,
waitable, QoS event) puts the wait back on rcl.
"""
from __future__ import annotations

import inspect
import os
import select
import threading
import time
from collections.abc import Callable, Coroutine, Generator
from contextlib import ExitStack
from typing import Any

from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, TimeoutObject
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Future, Task
from rclpy.waitable import NumberOfEntities

#: Kinds of rcl entity, in rclpy's dispatch order, and the WaitSet method adding each.
KINDS = ("timer", "subscription", "guard_condition", "client", "service")
ADD = {"timer": "add_timer", "subscription": "add_subscription", "guard_condition": "add_guard_condition",
       "client": "add_client", "service": "add_service"}
#: Seconds between two looks at the QoS event handlers (they only log warnings).
EVENT_CHECK_PERIOD = 1.0
EVENT_CHECK_NS = round(EVENT_CHECK_PERIOD * 1e9)
#: Nanoseconds in a second.
NS = 1_000_000_000
#: Longest wait made on the wake-up file instead of rcl (see _WakeGuard): a SIGINT that
#: rclpy's handler turns into a guard trigger and that the kernel hands to another thread
#: than the one waiting is seen at most this late (the main thread's wait sees it at once).
FAST_WAIT_MAX_NS = 200_000_000
#: select() takes no descriptor from FD_SETSIZE on.
_FD_SETSIZE = 1024
_monotonic_ns = time.monotonic_ns
_select = select.select
#: What runs a ready entity: (runner, entity, node, rclpy's take method for it).
_Work = tuple[Callable[[Any, Any, Any], None], Any, Any, Callable[[Any], Any]]


class _Resume:
    """Awaitable that drives a coroutine already started by hand to its end (a plain
    ``await`` would refuse a coroutine suspended in an ``await`` of its own)."""

    def __init__(self, coro: Coroutine[Any, Any, Any]) -> None:
        self.coro = coro

    def __await__(self) -> Generator[None, None, Any]:
        while True:
            try:
                self.coro.send(None)
            except StopIteration as stop:
                return stop.value
            yield


class Alarm:
    """A periodic call made by :class:`LeanExecutor`'s loop, on the steady clock.

    The schedule is an rcl timer's: calls at a fixed phase (``next_ns`` moves by exactly
    one period per call, so a late call does not shift the next one), and a call later
    than a whole period skips the periods it missed instead of catching up in a burst.
    """

    __slots__ = ("period_ns", "next_ns", "callback", "cancelled")

    def __init__(self, period_s: float, callback: Callable[[], Any], first_ns: int) -> None:
        self.period_ns = max(1, round(period_s * NS))
        self.next_ns = first_ns
        self.callback = callback
        self.cancelled = False

    def advance(self, now_ns: int) -> None:
        """The call at ``next_ns`` is being made: move to the next one after ``now_ns``
        (rcl_timer_call's rule)."""
        period = self.period_ns
        nxt = self.next_ns + period
        if nxt < now_ns:
            nxt += ((now_ns - nxt + period - 1) // period) * period
        self.next_ns = nxt


class _WakeGuard(GuardCondition):
    """The executor's guard condition, which also makes a file readable when triggered.

    Why: rclpy triggers the executor's guard (``wake``, ``create_task``, ``add_node``,
    ``shutdown``, a future's done-callback) only from Python, through this object. A wait
    whose only entities are this guard and the SIGINT guard can then be a ``select`` on
    the file: on this VM an rcl wait of 10 ms costs about 65 µs of CPU (rmw_fastrtps's
    condition variable, then rcl's bookkeeping), a select about 35 µs. The file lives as
    long as this object (closed when it is collected), so a trigger from another thread
    never writes to a descriptor closed or reused meanwhile.
    """

    def __init__(self, context: Any) -> None:
        super().__init__(callback=None, callback_group=None, context=context)
        fd: int | None = None
        try:
            fd = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)
        except (AttributeError, OSError):  # not Linux, or out of descriptors: rcl waits only
            fd = None
        if fd is not None and fd >= _FD_SETSIZE:
            os.close(fd)
            fd = None
        #: The wake-up file (an eventfd), None when there is none.
        self.fd = fd
        #: Triggered since the last drain (an rcl wait that saw the trigger drains the
        #: file too, so that the next select does not end at once for it).
        self.pending = False

    def trigger(self) -> None:
        if self.fd is not None:
            self.pending = True
            os.eventfd_write(self.fd, 1)  # before rcl's trigger, which raises once destroyed
        super().trigger()

    def drain(self) -> None:
        """Make the file unreadable again: call right after a wait, before the executor
        looks at what a trigger announces (stale lists, tasks, shutdown)."""
        self.pending = False
        try:
            os.eventfd_read(self.fd)  # type: ignore[arg-type]
        except BlockingIOError:  # nothing written since the last drain
            pass

    def __del__(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class _WorkCount:
    """rclpy's ``_WorkTracker`` (``shutdown`` waits on it for callbacks in progress) with
    an enter and exit that take no lock: only the spinning thread counts (under the GIL),
    and the condition is notified only while a ``shutdown`` waits. rclpy's takes and
    notifies a Condition twice per wake-up (about 5% of a 4-node tree's CPU at 100 Hz)."""

    def __init__(self) -> None:
        self._num_work_executing = 0
        self._waiters = 0
        self._work_condition = threading.Condition()

    def __enter__(self) -> None:
        self._num_work_executing += 1

    def __exit__(self, *exc: Any) -> None:
        self._num_work_executing -= 1
        if self._waiters:  # read after the decrement: a waiter that came later sees 0 itself
            with self._work_condition:
                self._work_condition.notify_all()

    def wait(self, timeout_sec: float | None = None) -> bool:
        if timeout_sec is not None and timeout_sec < 0.0:
            timeout_sec = None
        with self._work_condition:
            self._waiters += 1
            try:
                return self._work_condition.wait_for(lambda: self._num_work_executing == 0, timeout_sec)
            finally:
                self._waiters -= 1


class LeanExecutor(Executor):
    """Runs every callback on the calling thread, like ``SingleThreadedExecutor``,
    with the wait set cached between wake-ups (see the module docstring)."""

    #: rclpy's pending tasks, (task, entity, node); declared for mypy, which may see no rclpy.
    _tasks: list[tuple[Any, Any, Any]]
    #: rclpy's guard condition of the executor (here a _WakeGuard; None after shutdown).
    _guard: Any

    def __init__(self, *, context: Any = None, service_period: float = 0.0) -> None:
        """``service_period``: seconds a service request may wait before the executor
        looks (0: services are in every wait, as with rclpy's executors)."""
        super().__init__(context=context)
        self._guard.destroy()  # rclpy's, replaced by one with a wake-up file
        # Kept after shutdown drops self._guard: its file stays open while a wait may use it.
        self._wake_guard = _WakeGuard(self._context)
        self._guard = self._wake_guard
        self._work_tracker: Any = _WorkCount()
        self._service_period_ns = max(0, round(service_period * NS))
        self._next_service_ns = 0
        self._stale = True
        self._held = ExitStack()
        self._wait_set: Any = None
        #: (WaitSet.add_KIND, handles) for every kind of entity held, and without services.
        self._adds: list[tuple[Callable[[Any], Any], list[Any]]] = []
        self._adds_quick: list[tuple[Callable[[Any], Any], list[Any]]] = []
        self._kinds_quick: tuple[str, ...] = ()
        #: (waitable, node): action clients and servers, other waitables; QoS event handlers.
        self._waitables: list[tuple[Any, Any]] = []
        self._events: list[tuple[Any, Any]] = []
        self._next_event_check = 0
        #: Per kind, the work for a ready handle pointer (see _Work).
        self._by_pointer: dict[str, dict[int, _Work]] = {}
        self._kinds: tuple[str, ...] = ()
        #: The wake-up file of the guard, when a wait with all entities (``_fast``) or
        #: without the services (``_fast_quick``) holds nothing but the executor's own
        #: guards and can be a select on it (see _WakeGuard).
        self._wake_fds: tuple[int, ...] = ()
        self._fast = self._fast_quick = False
        #: Times the wait set was rebuilt, waits that held the services (with a
        #: service_period) and waits made on the wake-up file (tests and the benchmark
        #: look at them).
        self.rebuilds = 0
        self.service_waits = 0
        self.fast_waits = 0
        #: Periodic calls without an rcl timer (copied on change: callbacks may add or cancel).
        self._alarms: tuple[Alarm, ...] = ()
        #: From before the wait's timeout reads the alarms until the wait is over.
        self._waiting = False

    # -- alarms -----------------------------------------------------------------------------
    def add_alarm(self, period_s: float, callback: Callable[[], Any], first_in_s: float | None = None) -> Alarm:
        """Call ``callback`` every ``period_s`` seconds of the steady clock, first after
        ``first_in_s`` (default: one period), from this executor's thread."""
        alarm = Alarm(period_s, callback, 0)
        first = alarm.period_ns if first_in_s is None else max(0, round(first_in_s * NS))
        alarm.next_ns = _monotonic_ns() + first
        self._alarms = (*self._alarms, alarm)
        # Only a wait in progress (in another thread) must shorten its timeout; one added by
        # a callback of this executor is seen by the next wait (no early wake-up for it).
        if self._waiting and self._guard is not None:
            self._guard.trigger()
        return alarm

    def cancel_alarm(self, alarm: Alarm) -> None:
        """No more calls of ``alarm`` (also not one already due in this wake-up)."""
        alarm.cancelled = True
        self._alarms = tuple(a for a in self._alarms if a is not alarm)

    # -- what marks the cache stale -------------------------------------------------------
    def wake(self) -> None:
        self._stale = True
        super().wake()

    def add_node(self, node: Any) -> bool:
        self._stale = True
        added = super().add_node(node)
        hook = getattr(node, "on_lean_executor", None)
        if added and hook is not None:
            hook(self)
        return added

    def remove_node(self, node: Any) -> None:
        self._stale = True
        known = node in self.get_nodes()
        super().remove_node(node)
        hook = getattr(node, "on_lean_executor", None)
        if known and hook is not None:
            hook(None)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        done = super().shutdown(timeout_sec)
        self._release()
        return done

    def _release(self) -> None:
        self._wait_set = None
        held, self._held = self._held, ExitStack()
        held.close()
        self._stale = True

    # -- the cache --------------------------------------------------------------------------
    def _hold(self, handle: Any) -> bool:
        try:
            self._held.enter_context(handle)
        except InvalidHandle:  # destroyed since it was listed
            return False
        return True

    def _rebuild(self) -> None:
        self._release()
        self._stale = False  # before listing: a change from now on is seen next time
        self.rebuilds += 1
        handles: dict[str, list[Any]] = {kind: [] for kind in KINDS}
        by_pointer: dict[str, dict[int, _Work]] = {kind: {} for kind in KINDS}
        waitables: list[tuple[Any, Any]] = []
        events: list[tuple[Any, Any]] = []
        count = NumberOfEntities()
        for node in self.get_nodes():
            table: tuple[tuple[str, Any, Callable[[Any], Any]], ...] = (
                    ("timer", node.timers, self._take_timer),
                    ("subscription", node.subscriptions, self._take_subscription),
                    ("guard_condition", node.guards, self._take_guard_condition),
                    ("client", node.clients, self._take_client),
                    ("service", node.services, self._take_service))
            for kind, entities, take in table:
                for entity in entities:
                    if not self._hold(entity.handle):
                        continue
                    handles[kind].append(entity.handle)
                    runner: Callable[[Any, Any, Any], None] = self._run
                    if kind in ("timer", "subscription") and not inspect.iscoroutinefunction(entity.callback):
                        runner = self._run_plain_timer if kind == "timer" else self._run_plain_subscription
                    elif kind == "timer":
                        runner = self._run_timer
                    by_pointer[kind][entity.handle.pointer] = (runner, entity, node, take)
            for waitable in node.waitables:
                if self._hold(waitable):
                    (events if isinstance(waitable, EventHandler) else waitables).append((waitable, node))
                    count += waitable.get_num_entities()
        for gc in (self._guard, self._sigint_gc):
            if gc is not None and self._hold(gc.handle):
                handles["guard_condition"].append(gc.handle)
        context_handle: Any = self._context.handle
        self._held.enter_context(context_handle)
        count.num_subscriptions += len(handles["subscription"])
        count.num_timers += len(handles["timer"])
        count.num_clients += len(handles["client"])
        count.num_services += len(handles["service"])
        count.num_guard_conditions += len(handles["guard_condition"])
        self._wait_set = ws = _rclpy.WaitSet(
            count.num_subscriptions, count.num_guard_conditions, count.num_timers, count.num_clients,
            count.num_services, count.num_events, self._context.handle)
        self._adds = [(getattr(ws, ADD[kind]), handles[kind]) for kind in KINDS if handles[kind]]
        self._kinds = tuple(kind for kind in KINDS if by_pointer[kind])
        self._adds_quick = [(getattr(ws, ADD[kind]), handles[kind]) for kind in KINDS if handles[kind] and kind != "service"]
        self._kinds_quick = tuple(kind for kind in self._kinds if kind != "service")
        self._waitables, self._events, self._by_pointer = waitables, events, by_pointer
        # No guard of a node and no waitable: the wake-up file can stand for the guards
        # (the executor's, triggered through it, and the SIGINT one, see FAST_WAIT_MAX_NS).
        fd = self._wake_guard.fd
        own = fd is not None and not by_pointer["guard_condition"] and not waitables
        self._wake_fds = (fd,) if own and fd is not None else ()
        others = [kind for kind in KINDS if handles[kind] and kind != "guard_condition"]
        self._fast = own and not others
        self._fast_quick = own and others in ([], ["service"])
        self._next_event_check = 0  # look at the QoS events in the first wait
        self._next_service_ns = 0  # and at the services

    # -- spinning ---------------------------------------------------------------------------
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and run every callback that is ready."""
        # Every wake-up after a sleep runs with cold caches: each attribute, call and
        # temporary left out of the select's path shows in a 100 Hz loop's CPU.
        if self._is_shutdown:
            return
        if self._tasks:
            self._run_tasks()
        if self._stale or self._wait_set is None:
            self._rebuild()
        now = _monotonic_ns()
        # rclpy's timeout_sec_to_nsec, inline
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(float(timeout_sec) * NS)
        self._waiting = True  # before reading the alarms (add_alarm reads it after adding)
        alarms = self._alarms
        if alarms:  # wait no longer than until the soonest alarm
            left = alarms[0].next_ns
            for alarm in alarms:
                if alarm.next_ns < left:
                    left = alarm.next_ns
            left -= now
            if left < 0:
                left = 0
            if timeout_ns < 0 or left < timeout_ns:
                timeout_ns = left
        # Services (parameters, ~/start ...) are waited on at least every service_period,
        # not in every wait: a wait leaves them out only when it ends before they are due,
        # so a request waits at most service_period longer and no wake-up is added.
        fast = self._fast
        quick = False
        if self._service_period_ns:
            if timeout_ns < 0 or now + timeout_ns >= self._next_service_ns:
                self._next_service_ns = now + self._service_period_ns
                self.service_waits += 1
            else:
                quick, fast = True, self._fast_quick
        # QoS event handlers (incompatible QoS or type, one per publisher and event kind)
        # only log a warning: they are waited on once per EVENT_CHECK_PERIOD, not at every
        # wake-up (a DDS status stays set until taken, so none is missed, only later).
        events = False
        if self._events and now >= self._next_event_check:
            self._next_event_check = now + EVENT_CHECK_NS
            events, fast = True, False
        if fast and 0 <= timeout_ns <= FAST_WAIT_MAX_NS:
            # Nothing but the executor's guards to wait on: a select on the guard's file;
            # nothing of rcl's can be ready, so only alarms and tasks may have work.
            self.fast_waits += 1
            if _select(self._wake_fds, (), (), timeout_ns / NS)[0]:
                self._wake_guard.drain()
            self._waiting = False
            if self._is_shutdown:
                return
            if self._stale and not self._context.ok():
                raise ExternalShutdownException()
            if alarms:  # the due ones, counted as work in progress (shutdown waits on it)
                with self._work_tracker:
                    self._run_due(alarms)
        else:
            self._rcl_wait(timeout_ns, quick, events, alarms)
        if self._tasks:
            self._run_tasks()

    def _rcl_wait(self, timeout_ns: int, quick: bool, events: bool, alarms: tuple[Alarm, ...]) -> None:
        """Wait on rcl's wait set (``quick``: without the services; ``events``: with the
        QoS event handlers), then run what is ready and the alarms that are due."""
        ws = self._wait_set
        adds, kinds = (self._adds_quick, self._kinds_quick) if quick else (self._adds, self._kinds)
        waitables = self._waitables + self._events if events else self._waitables
        ws.clear_entities()
        for add, handles in adds:
            for handle in handles:
                add(handle)
        for waitable, _node in waitables:
            waitable.add_to_wait_set(ws)
        ws.wait(timeout_ns)
        self._waiting = False
        if self._wake_guard.pending:
            self._wake_guard.drain()
        if self._is_shutdown:
            return
        # A context shut down wakes the executor (rclpy registers wake() for it).
        if self._stale and not self._context.ok():
            raise ExternalShutdownException()
        ready = [(waitable, node) for waitable, node in waitables if waitable.is_ready(ws)] if waitables else ()
        work: list[_Work] = []
        for kind in kinds:
            pointers = ws.get_ready_entities(kind)
            if pointers:
                table = self._by_pointer[kind]
                work.extend(table[p] for p in pointers if p in table)
        # rclpy's order: waitables first (taken before the next wait), then timers,
        # subscriptions, guard conditions, clients, services. An entity created or
        # destroyed by a callback makes the lists stale: the rest stays ready in rcl and
        # runs after the next wait, which returns at once (rclpy would skip a destroyed one).
        with self._work_tracker:
            for waitable, node in ready:
                if self._stale:
                    break
                self._run(waitable, node, self._take_waitable)
            if alarms:  # where rclpy runs timers: after the waitables, before the rest
                self._run_due(alarms)
            for i, (runner, entity, node, take) in enumerate(work):
                if self._stale:
                    self._retrigger(work[i:])
                    break
                runner(entity, node, take)

    @staticmethod
    def _run_due(alarms: tuple[Alarm, ...]) -> None:
        """Call the alarms that are due now, each moved to its next time first."""
        now = _monotonic_ns()
        for alarm in alarms:
            if alarm.next_ns <= now and not alarm.cancelled:
                alarm.advance(now)
                alarm.callback()

    def _retrigger(self, skipped: list[_Work]) -> None:
        """A guard condition's trigger is used up by the wait that saw it: one left for
        the next wait must be triggered again (rclpy does the same)."""
        for _runner, entity, _node, take in skipped:
            if take == self._take_guard_condition:
                entity.trigger()

    def _run_plain_timer(self, timer: Any, node: Any, take: Any) -> None:
        """A timer with a plain (not async) callback: rclpy's _take_timer without the coroutine."""
        handle = timer.handle  # held entered since the rebuild: still valid
        if not handle.is_timer_ready():
            return  # rclpy's check for a timer cancelled after the wait
        group = timer.callback_group
        if not group.beginning_execution(timer):
            return
        try:
            handle.call_timer()
            timer.callback()
        finally:
            group.ending_execution(timer)

    def _run_timer(self, timer: Any, node: Any, take: Any) -> None:
        if timer.handle.is_timer_ready():
            self._run(timer, node, take)

    def _run_plain_subscription(self, sub: Any, node: Any, take: Any) -> None:
        group = sub.callback_group
        if not group.beginning_execution(sub):
            return
        try:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                if sub._callback_type is Subscription.CallbackType.MessageOnly:
                    sub.callback(taken[0])
                else:
                    sub.callback(*taken)
        finally:
            group.ending_execution(sub)

    def spin_once_until_future_complete(self, future: Future, timeout_sec: float | TimeoutObject | None = None) -> None:
        future.add_done_callback(lambda _f: self.wake())
        self.spin_once(timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec)

    def _run(self, entity: Any, node: Any, take: Callable[[Any], Any]) -> None:
        group = entity.callback_group
        if not group.beginning_execution(entity):
            return
        held = False
        try:
            call = take(entity)
            if call is None:
                return
            coro = call()
            try:
                coro.send(None)
            except StopIteration:
                return
            # It awaits something: finish it as a task, which ends the group's execution.
            held = True
            task = Task(self._finish, (coro, group, entity), executor=self)
            with self._tasks_lock:
                self._tasks.append((task, entity, node))
        finally:
            if not held:
                group.ending_execution(entity)

    @staticmethod
    async def _finish(coro: Coroutine[Any, Any, Any], group: Any, entity: Any) -> Any:
        try:
            return await _Resume(coro)
        finally:
            group.ending_execution(entity)

    def _run_tasks(self) -> None:
        """Run or resume every pending task once (rclpy's order: newest first); the first
        exception one raised is raised here, as ``SingleThreadedExecutor`` does."""
        with self._tasks_lock:
            tasks = list(self._tasks)
        error: BaseException | None = None
        for task, _entity, _node in reversed(tasks):
            if not task.executing() and not task.done():
                task()
                exc = task.exception()
                if exc is not None and error is None:
                    error = exc
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done()]
        if error is not None:
            raise error
