"""The blackboard: one key/value store per tree.

Unlike py_trees' process-global blackboard, each tree owns its own, so two trees in
one process (or a tree and its hot-reloaded successor) never share state by accident.
Reads are plain dict lookups (expressions evaluate against :attr:`Blackboard.data`
directly, and that dict keeps its identity for the tree's lifetime); writes go through
:meth:`Blackboard.set` / :meth:`Blackboard.update`, so observers can tell that
something changed without diffing, and so every value written is bounded
(:mod:`bt_ros.bounds`): a tree that feeds a value back into itself each tick fails
with a reason instead of exhausting memory.

A write of the value a key already holds (same class and equal, for the immutable
scalars of :func:`same_value`) changes nothing, not even :attr:`Blackboard.revision`;
every other write moves the revision and the key's :class:`Stamp`. That is what lets
``check`` and ``set`` skip an evaluation whose inputs did not change. The contract it
relies on: code that writes :attr:`Blackboard.data` directly (a plugin) also bumps
``revision`` (``revision += 1``, which then counts as a change of every key), or
better calls :meth:`Blackboard.set`.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Iterable, Iterator, Mapping, Protocol

from bt_ros.bounds import MAX_INT_BITS, MAX_TEXT_LENGTH, value_problem
from bt_ros.expressions import EvaluationError

__all__ = [
    "ALWAYS",
    "FIXED",
    "SCALARS",
    "Blackboard",
    "BlackboardValueError",
    "Held",
    "Stamp",
    "Stamps",
    "Watch",
    "same_value",
]

_PLAIN = frozenset({bool, float, type(None)})  # never over a limit: skip the call
#: low < i < high: i.bit_length() <= MAX_INT_BITS (two compares, no call)
INT_LOW, INT_HIGH = -(1 << MAX_INT_BITS), 1 << MAX_INT_BITS
#: Immutable classes whose equal values are interchangeable (float: see same_value).
SCALARS = frozenset({int, str, bool, bytes, float, type(None)})
MISSING: Any = object()  # a key not on the blackboard (no value is this object)


def same_value(old: Any, new: Any) -> bool:
    """Whether writing ``new`` over ``old`` would change nothing anyone can observe.

    Both of one class of :data:`SCALARS` and equal: ``1``, ``1.0`` and ``True``
    differ, a NaN differs from every NaN, and ``-0.0`` from ``0.0`` (they print
    differently). Containers always count as a change, even the same object (it may
    have been changed in place): ``[1] == [True]`` although they print differently,
    and comparing them costs as much as their size.
    """
    cls = new.__class__
    return (
        old.__class__ is cls and cls in SCALARS and old == new
        and (cls is not float or new != 0.0 or math.copysign(1.0, old) == math.copysign(1.0, new))
    )


class BlackboardValueError(EvaluationError):
    """A write refused: the value is over a limit or holds unencodable text.

    An EvaluationError, so every node that catches failed expressions (``set``,
    ``store:`` of ROS leaves) turns it into FAILURE with this reason.
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"value of {key!r} {problem}", None)
        self.key = key
        self.problem = problem


def refused(key: str, value: Any) -> BlackboardValueError | None:
    """The error writing ``value`` to ``key`` would raise, or None when it may be written."""
    cls = value.__class__
    if cls in _PLAIN:
        return None
    if cls is int:  # the commonest writes (counters), without a call
        if value.bit_length() <= MAX_INT_BITS:
            return None
    elif cls is str and value.isascii() and len(value) <= MAX_TEXT_LENGTH:
        return None
    problem = value_problem(value)
    return None if problem is None else BlackboardValueError(key, problem)


class Watch(Protocol):
    """What a memo holds: ``rev`` is the revision of the newest change it watches."""

    @property
    def rev(self) -> int: ...


class Stamp:
    """The revision of one key's last change. Nodes that read the key hold on to its
    stamp, so one attribute read tells them whether the key changed since they last
    evaluated (see :meth:`Blackboard.stamp`)."""

    __slots__ = ("rev",)

    def __init__(self, rev: int = 0) -> None:
        self.rev = rev

    def __repr__(self) -> str:
        return f"Stamp({self.rev})"


class Stamps:
    """Several keys' stamps read as one: ``rev`` is the newest of them."""

    __slots__ = ("stamps",)

    def __init__(self, stamps: tuple[Stamp, ...]) -> None:
        self.stamps = stamps

    @property
    def rev(self) -> int:
        newest = 0
        for stamp in self.stamps:
            if stamp.rev > newest:
                newest = stamp.rev
        return newest


#: A stamp no write ever moves (for nodes that read no key).
FIXED = Stamp(0)


class _Always:
    """A stamp newer on every read than on the one before (for nodes that must run on
    every tick: ``memo`` off)."""

    __slots__ = ("count",)

    def __init__(self) -> None:
        self.count = 2**62

    @property
    def rev(self) -> int:
        self.count += 1
        return self.count


#: What nodes watch when :attr:`Blackboard.memo` is off: they evaluate on every tick.
ALWAYS = _Always()


class Held:
    """``expression.holds(blackboard.data)``, evaluated again only after a key it reads
    changed (the memo of ``check``): True/False, or the reason it could not be
    evaluated. An error from running out of memory or stack is not a function of the
    values: the next call evaluates again. The conditions of ``guard``,
    ``precondition`` and ``pre_post`` are these."""

    __slots__ = ("expression", "_data", "_stamp", "_seen", "_held")

    def __init__(self, expression: Any, blackboard: Blackboard) -> None:
        self.expression = expression
        self._data = blackboard.data
        self._stamp = blackboard.stamp_of(expression.names)
        self._seen = -1
        self._held: bool | str = False

    def __call__(self) -> bool | str:
        changed = self._stamp.rev
        if changed > self._seen:
            self._seen = changed
            try:
                self._held = self.expression.holds(self._data)
            except EvaluationError as exc:
                self._held = str(exc)
                if isinstance(exc.__cause__, (MemoryError, RecursionError)):
                    self._seen = -1
        return self._held


class Blackboard:
    """Named values shared by the nodes of one tree."""

    __slots__ = ("data", "rev", "everything_at", "memo", "_stamps", "_initial")

    def __init__(self, initial: Mapping[str, Any] | None = None) -> None:
        self._initial = dict(initial or {})
        for key, value in self._initial.items():
            error = refused(key, value)
            if error is not None:  # the loader reports these with a position first
                raise ValueError(f"initial blackboard {error}")
        self.data: dict[str, Any] = copy.deepcopy(self._initial)
        #: :attr:`revision` as a plain attribute, for the hot loops (read it only).
        self.rev = 0
        #: The revision of the last change that may have touched every key: a reset, or
        #: a write around this class (``data`` written directly, then ``revision += 1``).
        self.everything_at = 0
        #: Whether nodes bound to this blackboard may skip evaluations whose inputs did
        #: not change (read at bind time; False gives the plain evaluation every tick).
        self.memo = True
        self._stamps: dict[str, Stamp] = {}

    @property
    def revision(self) -> int:
        """Incremented on every write that changes a value; lets publishers send
        snapshots only on change. Code that writes ``data`` directly increments it too."""
        return self.rev

    @revision.setter
    def revision(self, value: int) -> None:
        """A write around this class: a change of every key. Never goes back (nodes
        compare revisions), so ``revision = 0`` is taken for ``revision += 1``."""
        self.rev = self.everything_at = value = max(value, self.rev + 1)
        for stamp in self._stamps.values():
            stamp.rev = value

    def stamp(self, key: str) -> Stamp:
        """The stamp of ``key`` (made on first use; a key need not exist yet)."""
        stamp = self._stamps.get(key)
        if stamp is None:
            stamp = self._stamps[key] = Stamp(self.everything_at)
        return stamp

    def stamp_of(self, keys: Iterable[str]) -> Watch:
        """What a memo over ``keys`` watches: its ``rev`` is the revision of the newest
        change of one of them (:data:`FIXED` for no key; :data:`ALWAYS` when
        :attr:`memo` is off)."""
        if not self.memo:
            return ALWAYS
        stamps = tuple(self.stamp(key) for key in dict.fromkeys(keys))
        if not stamps:
            return FIXED
        return stamps[0] if len(stamps) == 1 else Stamps(stamps)

    def revision_of(self, key: str) -> int:
        """The revision of the last change of ``key`` (0: none since the start)."""
        stamp = self._stamps.get(key)
        return self.everything_at if stamp is None else stamp.rev

    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def set(self, key: str, value: Any) -> None:
        """Write one value; raises BlackboardValueError (nothing written) when refused.

        A value :func:`same_value` as the current one is not written (the key keeps
        its object) and does not move the revision.
        """
        cls = value.__class__
        if cls is int and INT_LOW < value < INT_HIGH:
            pass  # a counter: refused() without the call
        elif cls not in _PLAIN:
            error = refused(key, value)
            if error is not None:
                raise error
        data = self.data
        if same_value(data.get(key, MISSING), value):
            return
        data[key] = value
        self.rev = revision = self.rev + 1
        stamp = self._stamps.get(key)
        if stamp is None:
            self._stamps[key] = Stamp(revision)
        else:
            stamp.rev = revision

    def update(self, values: Mapping[str, Any]) -> None:
        """Write several values at once: all of them, or (BlackboardValueError) none.

        One revision for all the keys whose value changes; none when none does.
        """
        if values:
            for key, value in values.items():
                if value.__class__ not in _PLAIN:
                    error = refused(key, value)
                    if error is not None:
                        raise error
            data = self.data
            changed = [
                key for key, value in values.items()
                if not same_value(data.get(key, MISSING), value)
            ]
            if changed:
                self.rev = revision = self.rev + 1
                for key in changed:
                    data[key] = values[key]
                    self.stamp(key).rev = revision

    def reset(self) -> None:
        """Return to the values the tree file declared (every key counts as changed)."""
        data = self.data
        data.clear()  # keep the dict's identity: nodes hold on to it
        data.update(copy.deepcopy(self._initial))
        self.revision = self.rev + 1  # a change of every key

    def __contains__(self, key: object) -> bool:
        return key in self.data

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    def __repr__(self) -> str:
        return f"Blackboard({self.data!r})"
