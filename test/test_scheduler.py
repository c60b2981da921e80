"""The tick scheduler on its own: clocks are plain numbers the test moves, no ROS."""
from __future__ import annotations

from bt_ros.scheduler import MAX_DEADLINES, TickScheduler


class Clocks:
    def __init__(self) -> None:
        self.steady = 100.0
        self.tree = 5000.0


class Owner:
    """Stands for a node: waiting while ``running``."""

    def __init__(self) -> None:
        self.running = True


def make(clocks: Clocks, **kwargs) -> TickScheduler:
    return TickScheduler(steady=lambda: clocks.steady, tree_clock=lambda: clocks.tree, period=0.1,
                         still_waiting=lambda owner: getattr(owner, "running", True), **kwargs)


def test_an_early_request_ticks_now_unless_the_last_early_tick_was_too_recent():
    c = Clocks()
    s = make(c, min_interval=0.002)
    assert s.request() == 0.0 and not s.early_wanted
    s.ticked(early=True)
    c.steady += 0.0005
    wait = s.request()
    assert wait is not None and abs(wait - 0.0015) < 1e-9
    assert s.early_wanted and abs(s.early_delay() - 0.0015) < 1e-9
    c.steady += 0.002
    assert s.early_delay() == 0.0
    s.ticked(early=True)
    assert not s.early_wanted and s.early_delay() is None


def test_a_periodic_tick_does_not_delay_an_early_one_but_answers_pending_requests():
    c = Clocks()
    s = make(c, min_interval=0.002)
    s.ticked(early=False)
    c.steady += 0.0005  # a message lands just after the periodic tick
    assert s.request() == 0.0 and not s.early_wanted
    s.ticked(early=True)
    c.steady += 0.0005
    assert s.request() is not None and s.early_wanted  # the limit still holds between early ticks
    c.steady += 0.0005
    s.ticked(early=False)  # a periodic tick answers the pending request...
    assert not s.early_wanted and s.early_delay() is None
    c.steady += 0.0001
    wait = s.request()  # ...and does not restart the limit: still measured from the early tick
    assert wait is not None and abs(wait - 0.0009) < 1e-9


def test_early_ticks_stay_rate_limited_between_periodic_ones():
    """However often requests come, early ticks keep min_interval apart (500 Hz at 2 ms)."""
    c = Clocks()
    s = make(c, min_interval=0.002)
    early = 0
    step = 0.0001
    next_periodic = c.steady
    for _ in range(int(1.0 / step)):  # one second, a request every 0.1 ms
        c.steady += step
        if c.steady >= next_periodic:
            next_periodic += 0.1
            s.ticked(early=False)
        if s.request() == 0.0 or s.early_delay() == 0.0:
            s.ticked(early=True)
            early += 1
    assert 495 <= early <= 501


def test_early_ticks_off_means_no_early_ticks_and_no_deadlines():
    c = Clocks()
    s = make(c, early_enabled=False)
    assert s.request() is None
    s.at(c.tree + 1.0, Owner())
    assert s.next_deadline() is None


def test_deadlines_come_soonest_first_and_only_when_due():
    c = Clocks()
    s = make(c)
    a, b = Owner(), Owner()
    s.at(c.tree + 2.0, a)
    s.at(c.tree + 1.0, b)
    assert s.next_deadline() == c.tree + 1.0
    assert not s.take_due()
    c.tree += 1.0
    assert s.take_due()
    assert s.next_deadline() == c.tree + 1.0
    c.tree += 1.0
    assert s.take_due() and s.next_deadline() is None


def test_a_new_request_of_the_same_owner_replaces_its_old_deadline():
    c = Clocks()
    s = make(c)
    node = Owner()
    s.at(c.tree + 0.5, node)
    s.at(c.tree + 0.7, node)
    assert s.deadline_count == 1 and s.next_deadline() == c.tree + 0.7
    c.tree += 0.6
    assert not s.take_due()


def test_a_deadline_whose_owner_stopped_waiting_brings_no_tick():
    c = Clocks()
    s = make(c)
    node = Owner()
    s.at(c.tree + 0.5, node)
    node.running = False  # halted or finished before its deadline
    c.tree += 0.5
    assert not s.take_due()
    assert s.next_deadline() is None


def test_anonymous_deadlines_are_kept_apart_and_always_due():
    c = Clocks()
    s = make(c)
    s.at(c.tree + 0.5)
    s.at(c.tree + 0.6)
    assert s.deadline_count == 2
    c.tree += 0.55
    assert s.take_due() and s.deadline_count == 1


def test_runaway_mechanism_a_node_restarted_every_tick_never_multiplies_ticks():
    """Item 3 (tick-rate runaway), the mechanism: a wait_for restarted on every tick
    asks for a tick 0.5 s ahead each time and is halted in the same tick. Before the
    fix each of those deadlines brought a tick that asked for another one, so the rate
    grew with time; now the deadlines of halted nodes and replaced requests bring none."""
    c = Clocks()
    s = make(c)
    wait_for = Owner()
    deadline_ticks = 0
    step = 0.01
    next_periodic = c.tree
    for _ in range(int(60 / step)):  # one simulated minute at 10 Hz
        c.tree += step
        c.steady += step
        ticks = 0
        if c.tree >= next_periodic:
            next_periodic += 0.1
            ticks += 1
        if s.take_due():
            deadline_ticks += 1
            ticks += 1
        for _ in range(ticks):
            s.ticked(early=False)
            wait_for.running = True  # activated: asks for a tick at its timeout
            s.at(c.tree + 0.5, wait_for)
            wait_for.running = False  # the parallel failed and halted it
    assert deadline_ticks == 0
    assert s.deadline_count <= 1 and len(s._heap) <= 2 * s.deadline_count + 64


def test_a_legitimate_deadline_still_ticks_once_while_its_node_runs():
    c = Clocks()
    s = make(c)
    wait = Owner()
    s.at(c.tree + 0.3, wait)
    fired = 0
    for _ in range(100):
        c.tree += 0.01
        if s.take_due():
            fired += 1
    assert fired == 1


def test_live_deadlines_are_capped():
    c = Clocks()
    s = make(c)
    owners = [Owner() for _ in range(MAX_DEADLINES + 5)]
    for i, owner in enumerate(owners):
        s.at(c.tree + 1 + i * 1e-6, owner)
    assert s.deadline_count == MAX_DEADLINES
    s.at(c.tree + 0.5, owners[0])  # an owner already known may still move its deadline
    assert s.next_deadline() == c.tree + 0.5
    s.forget_deadlines()
    assert s.deadline_count == 0 and s.next_deadline() is None
