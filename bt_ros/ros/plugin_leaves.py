"""Base classes for plugin leaves that call a ROS action or service.

A team's leaf (registered through the ``bt_ros.leaves`` entry point) subclasses
:class:`ActionLeaf` or :class:`ServiceLeaf`, names its interface and fills in a few
hooks; everything that is easy to get wrong is inherited from the machinery the
tree-file ``ros_action`` / ``service`` actions use (:class:`~bt_ros.ros.leaves.ActionClientLeaf`,
:class:`~bt_ros.ros.leaves.ServiceClientLeaf`): waiting for the server without
blocking, acknowledgement/result/response timeouts, exactly one cancel request per
goal, a goal accepted after its leaf was halted cancelled on arrival, a server gone
from the ROS graph, and late replies of an ended activation ignored.

Every hook runs on the executor thread inside a tick (never in a ROS callback), so
it may read and write the blackboard. A hook that raises fails the leaf with the
exception as the reason (and a running goal is cancelled).
"""
from __future__ import annotations

from typing import Any, ClassVar

from bt_ros.fields import NUMBER, STRING, Field
from bt_ros.node import Node
from bt_ros.ros.leaves import ActionClientLeaf, ServiceClientLeaf
from bt_ros.status import FAILURE, RUNNING, SUCCESS, Status


def _interface(cls: type, declared: type | str | None, kind: str, attribute: str) -> type:
    """The interface class a plugin declared as a class or as ``"pkg/action/Name"``."""
    from bt_ros.ros.interfaces import import_interface

    if declared is None:
        raise TypeError(f"{cls.__qualname__} must set {attribute} (a class or 'pkg/{kind}/Name')")
    return import_interface(declared, kind) if isinstance(declared, str) else declared


def _check(cls: Any, values: dict[str, Any], field: str, default: str | None, declared: Any,
           kind: str, attribute: str) -> list:
    from bt_ros.ros.interfaces import InterfaceError
    from bt_ros.ros.kinds import name_problem

    problems: list = []
    name = values.get(field, default)
    what = "action" if kind == "action" else "service"
    if name is None:
        problems.append(f"{cls.KIND} needs {field!r}: its class gives no {attribute.replace('TYPE', 'NAME')}")
    else:
        problem = name_problem(name, what)
        if problem:
            problems.append((field, (), problem) if field in values else problem)
    try:
        _interface(cls, declared, kind, attribute)
    except (InterfaceError, TypeError, ImportError) as exc:
        problems.append(f"{cls.__qualname__}.{attribute}: {exc}")
    return problems


def _judged(node: Node, status: Any, hook: str) -> Status:
    """A judging hook's answer: SUCCESS or FAILURE (RUNNING would judge again forever)."""
    if status is SUCCESS:
        return SUCCESS
    if status is FAILURE:
        if node.reason is None:
            node.reason = f"{hook} returned FAILURE"
        return FAILURE
    node.reason = f"{hook} returned {status!r}, not SUCCESS or FAILURE"
    return FAILURE


class _PluginHooks:
    """What both plugin bases add to their client leaf: declared writes and the blackboard."""

    #: Blackboard keys the hooks write (for the loader's read-before-write checks).
    WRITES: ClassVar[frozenset[str]] = frozenset()
    bb: Any

    @classmethod
    def writes(cls, values: dict[str, Any]) -> set[str]:
        return set(cls.WRITES)

    @property
    def blackboard(self) -> Any:
        """The tree's blackboard (``get``/``set``), for hooks that are not handed it."""
        return self.bb

    def on_failure(self, reason: str) -> None:
        """Hook (see each base): the leaf FAILS with ``reason``."""

    def _failed(self, reason: str) -> Status:
        """The machinery's failure hook: record why, tell the plugin, FAIL."""
        self.fail(reason)  # type: ignore[attr-defined]  # a Leaf method: the mixin sits before the leaf base
        self.on_failure(reason)
        return FAILURE


class ActionLeaf(_PluginHooks, ActionClientLeaf):
    """A leaf that sends one goal per activation and judges its result.

    Set ``ACTION_TYPE`` (a class or ``"pkg/action/Name"``) and ``ACTION_NAME`` (or
    let tree files give ``ros_action``); implement :meth:`make_goal`, and optionally
    :meth:`on_feedback`, :meth:`on_result` and :meth:`on_failure`. The fields
    ``ros_action``, ``timeout``, ``ack_timeout`` and ``wait_timeout`` come with the
    class; add your own with ``FIELDS = ActionLeaf.FIELDS + (Field(...),)``: their
    values are in ``self.fields``.
    """

    KIND = Node.KIND  # a subclass must set its own
    ACTION_TYPE: ClassVar[type | str | None] = None
    ACTION_NAME: ClassVar[str | None] = None
    #: Defaults of the timeouts (seconds): result, acceptance, server discovery.
    TIMEOUT: ClassVar[float] = 600.0
    ACK_TIMEOUT: ClassVar[float] = 5.0
    WAIT_TIMEOUT: ClassVar[float] = 5.0
    LOCALS: ClassVar[frozenset[str]] = frozenset()
    FIELDS = (
        Field("ros_action", STRING, "Action server name (default: the class's ACTION_NAME)."),
        Field("timeout", NUMBER, "Seconds for the result (default: the class's TIMEOUT).", minimum=0),
        Field("ack_timeout", NUMBER, "Seconds for the server to accept or reject the goal.", minimum=0),
        Field("wait_timeout", NUMBER, "Seconds to wait for the server to appear.", minimum=0),
    )

    def __init__(self, name: str, ros_action: str | None = None, timeout: float | None = None,
                 ack_timeout: float | None = None, wait_timeout: float | None = None, **fields: Any) -> None:
        cls = type(self)
        super().__init__(
            name, ros_action or cls.ACTION_NAME or "", _interface(cls, cls.ACTION_TYPE, "action", "ACTION_TYPE"),
            cls.TIMEOUT if timeout is None else timeout,
            cls.ACK_TIMEOUT if ack_timeout is None else ack_timeout,
            cls.WAIT_TIMEOUT if wait_timeout is None else wait_timeout,
            wants_feedback=cls.on_feedback is not ActionLeaf.on_feedback,
        )
        #: The values of the subclass's own fields.
        self.fields = fields

    @classmethod
    def check(cls, values: dict[str, Any], n_children: int) -> list:
        return _check(cls, values, "ros_action", cls.ACTION_NAME, cls.ACTION_TYPE, "action", "ACTION_TYPE")

    # -- hooks for subclasses ---------------------------------------------------------
    def make_goal(self, blackboard: Any) -> Any:
        """The goal to send (an ``ACTION_TYPE.Goal``), built when the leaf starts."""
        raise NotImplementedError(f"{type(self).__qualname__} must implement make_goal")

    def on_feedback(self, feedback: Any) -> Status | None:
        """The latest feedback since the last tick. Return None (or RUNNING) to go on;
        SUCCESS or FAILURE ends the leaf with it and cancels the goal."""
        return None

    def on_result(self, result: Any) -> Status:
        """Judge the result of a SUCCEEDED goal: SUCCESS or FAILURE."""
        return SUCCESS

    def on_failure(self, reason: str) -> None:
        """The goal could not be done: no server, rejected, aborted, cancelled by
        someone else, a timeout, or the server left. The leaf then FAILS with ``reason``."""

    # -- the machinery's hooks ----------------------------------------------------------
    def _build_goal(self) -> Any:
        return self.make_goal(self.bb)

    def _take_feedback(self, feedback: Any) -> Status | None:
        status = self.on_feedback(feedback)
        if status is None or status is RUNNING:
            return None
        return _judged(self, status, "on_feedback")

    def _judge_result(self, result: Any) -> Status:
        return _judged(self, self.on_result(result), "on_result")


class ServiceLeaf(_PluginHooks, ServiceClientLeaf):
    """A leaf that makes one service call per activation and judges the response.

    Set ``SERVICE_TYPE`` (a class or ``"pkg/srv/Name"``) and ``SERVICE_NAME`` (or
    let tree files give ``service``); implement :meth:`make_request` and
    :meth:`on_response`, optionally :meth:`on_failure`. The fields ``service``,
    ``timeout`` and ``wait_timeout`` come with the class (see :class:`ActionLeaf`
    for adding your own).
    """

    KIND = Node.KIND  # a subclass must set its own
    SERVICE_TYPE: ClassVar[type | str | None] = None
    SERVICE_NAME: ClassVar[str | None] = None
    TIMEOUT: ClassVar[float] = 30.0
    WAIT_TIMEOUT: ClassVar[float] = 5.0
    LOCALS: ClassVar[frozenset[str]] = frozenset()
    FIELDS = (
        Field("service", STRING, "Service name (default: the class's SERVICE_NAME)."),
        Field("timeout", NUMBER, "Seconds for the response (default: the class's TIMEOUT).", minimum=0),
        Field("wait_timeout", NUMBER, "Seconds to wait for the server to appear.", minimum=0),
    )

    def __init__(self, name: str, service: str | None = None, timeout: float | None = None,
                 wait_timeout: float | None = None, **fields: Any) -> None:
        cls = type(self)
        super().__init__(
            name, service or cls.SERVICE_NAME or "", _interface(cls, cls.SERVICE_TYPE, "srv", "SERVICE_TYPE"),
            cls.TIMEOUT if timeout is None else timeout,
            cls.WAIT_TIMEOUT if wait_timeout is None else wait_timeout,
        )
        self.fields = fields

    @classmethod
    def check(cls, values: dict[str, Any], n_children: int) -> list:
        return _check(cls, values, "service", cls.SERVICE_NAME, cls.SERVICE_TYPE, "srv", "SERVICE_TYPE")

    # -- hooks for subclasses ---------------------------------------------------------
    def make_request(self, blackboard: Any) -> Any:
        """The request to send (a ``SERVICE_TYPE.Request``), built when the leaf starts."""
        raise NotImplementedError(f"{type(self).__qualname__} must implement make_request")

    def on_response(self, response: Any) -> Status:
        """Judge the response: SUCCESS or FAILURE."""
        raise NotImplementedError(f"{type(self).__qualname__} must implement on_response")

    def on_failure(self, reason: str) -> None:
        """The call could not be made or answered: no server, a timeout, the server
        left, or rclpy failed it. The leaf then FAILS with ``reason``."""

    # -- the machinery's hooks ----------------------------------------------------------
    def _build_request(self) -> Any:
        return self.make_request(self.bb)

    def _judge_response(self, response: Any) -> Status:
        return _judged(self, self.on_response(response), "on_response")


__all__ = ["ActionLeaf", "ServiceLeaf"]
