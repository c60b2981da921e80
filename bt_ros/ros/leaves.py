"""Leaves that talk to ROS: publish, call a service, send an action goal, read a topic.

None of them blocks: each starts its work when activated, returns RUNNING while it
is in flight, and cancels what it started when halted. Timeouts read the tree's
clock (ROS time). Replies arriving for an activation that has ended (halted, timed
out) are recognised by a per-activation token and change nothing, except that a
goal accepted after its leaf was halted is cancelled at once, so no goal is ever
left running on a server (the orphaned-goal trap of Nav2 #6426 / BT.ROS2 #18).
While a goal or request is in flight, the server's presence in the ROS graph is
checked from ticks every PRESENCE_PERIOD seconds (a graph query, never a wait).

The goal and request machinery lives once, in :class:`ActionClientLeaf` and
:class:`ServiceClientLeaf`; the tree-file kinds (:class:`ActionGoal`,
:class:`ServiceCall`) and the plugin bases of :mod:`bt_ros.ros.plugin_leaves` only
fill in their hooks.

Instances are created by :mod:`bt_ros.ros.kinds` from checked tree-file fields.
"""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from enum import Enum
from typing import Any

from rclpy.serialization import serialize_message

from bt_ros.blackboard import Blackboard
from bt_ros.expressions import EvaluationError, Expression
from bt_ros.node import Context, Leaf, Node
from bt_ros.ros.binding import RosBinding
from bt_ros.ros.interfaces import InterfaceError, build_message
from bt_ros.status import FAILURE, RUNNING, SUCCESS, Status
from bt_ros.templates import CompiledValue

#: Seconds between checks that the server of an in-flight goal or request is still
#: in the ROS graph (made from ticks: at low tick rates, less often).
PRESENCE_PERIOD = 0.5


def _binding(ctx: Context, node: Node) -> RosBinding:
    ros = ctx.extras.get("ros")
    if ros is None:
        raise RuntimeError(f"{node.path}: {node.KIND} needs the ROS executor (bt_executor) to run")
    return ros


class _Message:
    """A message to build from field values: prebuilt once when they are all constant;
    otherwise (:meth:`latest`) rebuilt only when a blackboard key its fields read changed."""

    def __init__(self, msg_type: type, values: CompiledValue | None) -> None:
        self.msg_type = msg_type
        self.values = values
        self._fixed: Any = None
        if values is None or values.is_constant:
            self._fixed = build_message(msg_type, values.render({}) if values is not None else None)
        self._names: tuple[str, ...] = tuple(sorted(values.names)) if values is not None else ()
        self._last: Any = None
        self._built_at = -1  # the watched keys' newest change when _last was built (-1: none)
        self._board: Any = None
        self._watch: Any = None  # the blackboard's stamps of the keys the fields read

    def build(self, data: Mapping[str, Any]) -> Any:
        """A message for ``data`` (a new one unless every field is constant)."""
        if self._fixed is not None:
            return self._fixed
        return build_message(self.msg_type, self.values.render(data))  # type: ignore[union-attr]

    def latest(self, board: Blackboard) -> Any:
        """The message for ``board``'s values now: the one built last time unless a key
        the fields read has changed since (``Blackboard.stamp_of``; with the
        blackboard's ``memo`` off, every time). Why this is exact: templates are pure
        over the names they read (:attr:`CompiledValue.names`), every change of a key
        moves its stamp, and a failed build (a missing key, a bad value) is not kept."""
        if self._fixed is not None:
            return self._fixed
        if board is not self._board:
            self._board, self._watch, self._built_at = board, board.stamp_of(self._names), -1
        changed = self._watch.rev
        if 0 <= self._built_at and changed <= self._built_at:
            return self._last
        self._last = msg = build_message(self.msg_type, self.values.render(board.data))  # type: ignore[union-attr]
        self._built_at = changed
        return msg


def _store(stores: Mapping[str, Expression], data: dict, blackboard: Any, local: Mapping[str, Any]) -> None:
    """Evaluate every store expression first, then write them together."""
    out = {key: expr.evaluate(data, local) for key, expr in stores.items()}
    blackboard.update(out)


class RosLeaf(Leaf):
    """Shared parts of the ROS leaves."""

    NEEDS_ROS = True
    KIND = "action"
    #: When ``_server_gone`` next asks the graph (set in __init__ and when work is sent).
    next_presence_check: float

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.ros = _binding(ctx, self)
        self.bb = ctx.blackboard

    def _elapsed(self, since: float) -> float:
        return self.ctx.clock() - since

    def _server_gone(self, is_ready: Any) -> bool:
        """Whether ``is_ready()`` (a graph query) says the server left, asked at most
        every PRESENCE_PERIOD s."""
        now = self.ctx.clock()
        if now < self.next_presence_check:
            return False
        self.next_presence_check = now + PRESENCE_PERIOD
        return not is_ready()


class TopicPublish(RosLeaf):
    """Publishes one message, then SUCCESS."""

    NEVER_RUNNING = True

    def __init__(self, name: str, topic: str, msg_type: type, msg: CompiledValue | None, qos: tuple) -> None:
        super().__init__(name)
        self.topic, self.qos = topic, qos
        self.message = _Message(msg_type, msg)
        #: The message published last and, once it was published twice, its CDR bytes:
        #: rclpy publishes bytes as they are (``publish_raw``), without converting the
        #: message to C and serializing it again on every tick (9.7 -> 7.4 us for an
        #: Empty, 18.8 -> 7.0 us for a PoseStamped on the dev VM).
        self._sent: Any = None
        self._raw: bytes | None = None

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.publisher = self.ros.publisher(self.topic, self.message.msg_type, self.qos)

    def on_start(self) -> Status:
        try:
            msg = self.message.latest(self.bb)
        except (EvaluationError, InterfaceError) as exc:
            return self.fail(f"cannot build the message for {self.topic}: {exc}")
        if msg is self._sent:  # unchanged since the last publish: its bytes, serialized once
            raw = self._raw
            if raw is None:
                raw = self._raw = serialize_message(msg)
            self.publisher.publish(raw)
        else:  # a new message is published as it is (serializing it too would cost more)
            self._sent, self._raw = msg, None
            self.publisher.publish(msg)
        return SUCCESS

    def on_running(self) -> Status:  # pragma: no cover - never RUNNING
        return SUCCESS

    def details(self) -> str:
        return f"publish {self.topic}"


class ServiceClientLeaf(RosLeaf):
    """What every service-calling leaf shares (the tree-file ``service`` action and
    plugins' :class:`~bt_ros.ros.plugin_leaves.ServiceLeaf`): wait for the server,
    send, a response timeout, a server gone from the graph, and withdrawing the
    request on halt. Subclasses give the request and judge the response through the
    ``_build_request`` / ``_judge_response`` / ``_failed`` hooks."""

    def __init__(self, name: str, service: str, srv_type: type, timeout: float, wait_timeout: float) -> None:
        super().__init__(name)
        self.service, self.srv_type = service, srv_type
        self.timeout, self.wait_timeout = timeout, wait_timeout
        self.future: Any = None
        self.token = 0
        self.started = self.sent = 0.0
        self.next_presence_check = 0.0

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.client = self.ros.service_client(self.service, self.srv_type)

    # -- hooks ---------------------------------------------------------------------
    def _build_request(self) -> Any:
        raise NotImplementedError

    def _judge_response(self, response: Any) -> Status:
        raise NotImplementedError

    def _failed(self, reason: str) -> Status:
        """Every failure of the call goes through here (plugins hear of it)."""
        return self.fail(reason)

    # -- ticks -----------------------------------------------------------------------
    def on_start(self) -> Status:
        self.token += 1
        self.future = None
        self.started = self.ctx.clock()
        self.ctx.request_tick_at(self.started + self.wait_timeout)
        return self.on_running()

    def on_running(self) -> Status:
        if self.future is None:
            if not self.client.service_is_ready():
                if self._elapsed(self.started) >= self.wait_timeout:
                    return self._failed(f"service {self.ros.resolved(self.service, True)} not available "
                                        f"after {self.wait_timeout:g} s")
                return RUNNING
            return self._send()
        if not self.future.done():
            if self._elapsed(self.sent) >= self.timeout:
                self._withdraw()
                return self._failed(f"no response from {self.ros.resolved(self.service, True)} "
                                    f"within {self.timeout:g} s")
            if self._server_gone(self.client.service_is_ready):
                self._withdraw()
                return self._failed(f"service {self.ros.resolved(self.service, True)} is gone from the ROS "
                                    "graph while a request was in flight")
            return RUNNING
        future, self.future = self.future, None
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 - the call failed in rclpy
            return self._failed(f"call to {self.service} failed: {exc}")
        if response is None:
            return self._failed(f"call to {self.service} was not answered")
        return self._judge_response(response)

    def _send(self) -> Status:
        try:
            request = self._build_request()
        except Exception as exc:  # noqa: BLE001 - a bad request fails the leaf, whoever built it
            return self._failed(f"cannot build the request for {self.service}: {exc}")
        self.sent = self.ctx.clock()
        self.next_presence_check = self.sent + PRESENCE_PERIOD
        self.ctx.request_tick_at(self.sent + self.timeout)
        self.future = self.client.call_async(request)
        token = self.token
        self.future.add_done_callback(lambda _f: self._answered(token))
        return RUNNING

    def _answered(self, token: int) -> None:
        if token == self.token and self.future is not None:
            self.ros.request_tick()

    def _withdraw(self) -> None:
        if self.future is not None and not self.future.done():
            self.client.remove_pending_request(self.future)
        self.future = None
        self.token += 1

    def on_halt(self) -> None:
        # A late response then finds no pending request and changes nothing.
        self._withdraw()

    def details(self) -> str:
        return f"call {self.service}"


class ServiceCall(ServiceClientLeaf):
    """The tree-file service call: request fields, a ``success`` expression, ``store``."""

    LOCALS = frozenset({"response"})

    def __init__(self, name: str, service: str, srv_type: Any, request: CompiledValue | None,
                 success: Expression | None, store: Mapping[str, Expression], timeout: float,
                 wait_timeout: float) -> None:
        super().__init__(name, service, srv_type, timeout, wait_timeout)
        self.request = _Message(srv_type.Request, request)
        self.success = success
        self.default_success = "success" in srv_type.Response.get_fields_and_field_types()
        self.store = dict(store)

    def _build_request(self) -> Any:
        return self.request.build(self.bb.data)

    def _judge_response(self, response: Any) -> Status:
        local = {"response": response}
        data = self.bb.data
        try:
            if self.success is not None:
                ok = self.success.holds(data, local)
            else:
                ok = bool(response.success) if self.default_success else True
            if self.store:
                _store(self.store, data, self.bb, local)
        except EvaluationError as exc:
            return self.fail(str(exc))
        if ok:
            return SUCCESS
        message = getattr(response, "message", "")
        why = f"{self.success.source!r} is false" if self.success is not None else "response.success is false"
        return self.fail(f"{self.service}: {why}" + (f" ({message})" if message else ""))


#: How many cancelled goal ids an action leaf remembers (each gets one cancel request).
_KEEP_CANCELLED = 256


class GoalPhase(Enum):
    """Where the current activation of an action leaf is."""

    IDLE = "idle"
    WAITING_FOR_SERVER = "waiting for server"
    SENT = "sent"  # goal sent, acceptance not known yet
    REJECTED = "rejected"
    ERROR = "error"  # sending or getting the result failed in rclpy (``error`` says how)
    RUNNING = "running"  # accepted, result pending
    DONE = "done"  # result received


class ActionClientLeaf(RosLeaf):
    """What every goal-sending leaf shares (the tree-file ``ros_action`` action and
    plugins' :class:`~bt_ros.ros.plugin_leaves.ActionLeaf`): wait for the server,
    send, acknowledgement and result timeouts, a server gone from the graph, exactly
    one cancel request per goal, and a goal accepted after its activation ended
    cancelled on arrival. Subclasses give the goal, take feedback and judge a
    succeeded result through the ``_build_goal`` / ``_take_feedback`` /
    ``_judge_result`` / ``_failed`` hooks, all called from ticks."""

    def __init__(self, name: str, action: str, action_type: type, timeout: float, ack_timeout: float,
                 wait_timeout: float, wants_feedback: bool) -> None:
        super().__init__(name)
        self.action, self.action_type = action, action_type
        self.timeout, self.ack_timeout, self.wait_timeout = timeout, ack_timeout, wait_timeout
        #: rclpy keeps a goal's feedback callback until its result is received, so one
        #: is registered only when feedback is used (see _forget_feedback).
        self.wants_feedback = wants_feedback
        self.token = 0
        self.state = GoalPhase.IDLE
        self.handle: Any = None
        self.result: Any = None  # the wrapped result: .status and .result
        self.last_feedback: Any = None
        self.error = ""
        self.started = self.sent = self.accepted = 0.0
        self.next_presence_check = 0.0
        #: Goal ids we asked to cancel, so each goal gets exactly one cancel request
        #: (the most recent ones: a tree that runs for weeks must not grow this forever).
        self.cancelled: OrderedDict[bytes, None] = OrderedDict()

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.client = self.ros.action_client(self.action, self.action_type)

    # -- hooks ---------------------------------------------------------------------
    def _build_goal(self) -> Any:
        raise NotImplementedError

    def _take_feedback(self, feedback: Any) -> Status | None:
        """The latest feedback since the last tick; SUCCESS or FAILURE ends the goal."""
        return None

    def _judge_result(self, result: Any) -> Status:
        raise NotImplementedError

    def _failed(self, reason: str) -> Status:
        """Every failure of the goal goes through here (plugins hear of it)."""
        return self.fail(reason)

    # -- ticks -----------------------------------------------------------------------
    def on_start(self) -> Status:
        self.token += 1
        self.state = GoalPhase.WAITING_FOR_SERVER
        self.handle = self.result = self.last_feedback = None
        self.started = self.ctx.clock()
        self.ctx.request_tick_at(self.started + self.wait_timeout)
        return self.on_running()

    def on_running(self) -> Status:
        state = self.state
        if state is GoalPhase.RUNNING:
            ended = self._apply_feedback()
            if ended is not None:
                return ended
            if self._elapsed(self.accepted) >= self.timeout:
                self._drop_goal()
                return self._failed(f"no result from {self.action} within {self.timeout:g} s (goal cancelled)")
            if self._server_gone(self.client.server_is_ready):
                # Cancel all the same: a server that only dropped out of the graph for a
                # moment must not keep running a goal nobody follows any more.
                goal = bytes(self.handle.goal_id.uuid).hex()[:8]
                self._drop_goal()
                return self._failed(f"action server {self.ros.resolved(self.action)} is gone from the ROS graph "
                                    f"while goal {goal} was active (cancel sent)")
            return RUNNING
        if state is GoalPhase.WAITING_FOR_SERVER:
            if self.client.server_is_ready():
                return self._send()
            if self._elapsed(self.started) >= self.wait_timeout:
                return self._failed(f"action server {self.ros.resolved(self.action)} not available "
                                    f"after {self.wait_timeout:g} s")
            return RUNNING
        if state is GoalPhase.SENT:
            if self._elapsed(self.sent) >= self.ack_timeout:
                self.token += 1  # a late acceptance is cancelled on arrival
                return self._failed(f"goal to {self.action} not acknowledged within {self.ack_timeout:g} s")
            if self._server_gone(self.client.server_is_ready):
                self.token += 1
                return self._failed(f"action server {self.ros.resolved(self.action)} is gone from the ROS graph "
                                    "before it acknowledged the goal")
            return RUNNING
        if state is GoalPhase.REJECTED:
            return self._failed(f"goal rejected by {self.ros.resolved(self.action)}")
        if state is GoalPhase.ERROR:
            return self._failed(self.error)
        # DONE
        ended = self._apply_feedback()
        return ended if ended is not None else self._finish()

    def _send(self) -> Status:
        try:
            goal = self._build_goal()
        except Exception as exc:  # noqa: BLE001 - a bad goal fails the leaf, whoever built it
            return self._failed(f"cannot build the goal for {self.action}: {exc}")
        token = self.token
        self.sent = self.ctx.clock()
        self.next_presence_check = self.sent + PRESENCE_PERIOD
        self.ctx.request_tick_at(self.sent + self.ack_timeout)
        self.state = GoalPhase.SENT
        on_feedback = (lambda fb: self._on_feedback(token, fb)) if self.wants_feedback else None
        future = self.client.send_goal_async(goal, feedback_callback=on_feedback)
        future.add_done_callback(lambda f: self._on_response(token, f))
        return RUNNING

    def _drop_goal(self) -> None:
        """Give up the running goal: cancel it and ignore whatever it still sends."""
        self._cancel(self.handle)
        self.token += 1

    # -- callbacks (executor thread, between ticks) ---------------------------------
    def _on_response(self, token: int, future: Any) -> None:
        try:
            handle = future.result()
        except Exception as exc:  # noqa: BLE001
            if token == self.token:
                self.state, self.error = GoalPhase.ERROR, f"sending the goal to {self.action} failed: {exc}"
                self.ros.request_tick()
            return
        if handle is None:
            return
        if token != self.token:
            # The activation that sent this goal is over (halted or timed out before the
            # acknowledgement): the goal must not run on unattended.
            if handle.accepted:
                self._cancel(handle)
                # Asking for the result (and ignoring it) lets rclpy drop the goal's
                # feedback callback once the goal has ended.
                handle.get_result_async()
            else:
                self._forget_feedback(handle)
            return
        if not handle.accepted:
            self._forget_feedback(handle)
            self.state = GoalPhase.REJECTED
        else:
            self.handle = handle
            self.accepted = self.ctx.clock()
            self.next_presence_check = self.accepted + PRESENCE_PERIOD
            self.ctx.request_tick_at(self.accepted + self.timeout)
            self.state = GoalPhase.RUNNING
            handle.get_result_async().add_done_callback(lambda f: self._on_result(token, f))
        self.ros.request_tick()

    def _forget_feedback(self, handle: Any) -> None:
        """rclpy's ActionClient never drops the feedback callback of a rejected goal;
        the client is shared and outlives reloads, so a retried rejection would grow
        it without bound."""
        callbacks = getattr(self.client, "_feedback_callbacks", None)
        if isinstance(callbacks, dict):
            callbacks.pop(bytes(handle.goal_id.uuid), None)

    def _on_result(self, token: int, future: Any) -> None:
        if token != self.token:
            return
        try:
            self.result = future.result()
        except Exception as exc:  # noqa: BLE001
            self.state, self.error = GoalPhase.ERROR, f"getting the result of {self.action} failed: {exc}"
        else:
            self.state = GoalPhase.DONE
        self.ros.request_tick()

    def _on_feedback(self, token: int, feedback: Any) -> None:
        if token == self.token:
            self.last_feedback = feedback.feedback

    def _apply_feedback(self) -> Status | None:
        """Hand the latest feedback to the subclass; a SUCCESS or FAILURE it returns
        ends the goal (cancelled if still running) with that status."""
        feedback, self.last_feedback = self.last_feedback, None
        if feedback is None:
            return None
        ended = self._take_feedback(feedback)
        if ended is None or ended is RUNNING:
            return None
        if self.state is GoalPhase.RUNNING:
            self._drop_goal()
        if ended is FAILURE and self.reason is None:
            self.reason = f"{self.action}: ended by its feedback"
        return ended

    def _finish(self) -> Status:
        from action_msgs.msg import GoalStatus

        status = self.result.status
        if status == GoalStatus.STATUS_ABORTED:
            return self._failed(f"goal aborted by {self.action}")
        if status == GoalStatus.STATUS_CANCELED:
            return self._failed(f"goal canceled by {self.action} (not by this tree)")
        if status != GoalStatus.STATUS_SUCCEEDED:
            return self._failed(f"goal ended with status {status}")
        return self._judge_result(self.result.result)

    # -- halting -------------------------------------------------------------------
    def _cancel(self, handle: Any) -> None:
        goal_id = bytes(handle.goal_id.uuid)
        if goal_id in self.cancelled:
            return
        self.cancelled[goal_id] = None
        if len(self.cancelled) > _KEEP_CANCELLED:
            self.cancelled.popitem(last=False)
        future = handle.cancel_goal_async()
        future.add_done_callback(lambda f: self._on_cancel_response(goal_id, f))

    def _on_cancel_response(self, goal_id: bytes, future: Any) -> None:
        try:
            response = future.result()
            ok = response is not None and len(response.goals_canceling) > 0
        except Exception:  # noqa: BLE001
            ok = False
        note = "confirmed" if ok else "not confirmed (the goal may have finished already)"
        self.ctx.logger.debug(f"{self.path}: cancel of goal {goal_id.hex()[:8]} {note}")

    def on_halt(self) -> None:
        if self.state is GoalPhase.RUNNING and self.handle is not None:
            self._cancel(self.handle)
        # SENT: the acknowledgement is still on its way; bumping the token makes
        # _on_response cancel the goal the moment it is accepted.
        self.token += 1
        self.state = GoalPhase.IDLE

    def details(self) -> str:
        return f"goal {self.action}"


class ActionGoal(ActionClientLeaf):
    """The tree-file action goal: goal fields, ``success``, ``store`` and ``feedback``."""

    LOCALS = frozenset({"result", "feedback", "status"})

    def __init__(self, name: str, action: str, action_type: Any, goal: CompiledValue | None,
                 success: Expression | None, store: Mapping[str, Expression],
                 feedback: Mapping[str, Expression], timeout: float, ack_timeout: float,
                 wait_timeout: float) -> None:
        super().__init__(name, action, action_type, timeout, ack_timeout, wait_timeout, bool(feedback))
        self.goal = _Message(action_type.Goal, goal)
        self.success = success
        self.store, self.feedback_store = dict(store), dict(feedback)

    def _build_goal(self) -> Any:
        return self.goal.build(self.bb.data)

    def _take_feedback(self, feedback: Any) -> Status | None:
        try:
            _store(self.feedback_store, self.bb.data, self.bb, {"feedback": feedback})
        except EvaluationError as exc:
            self.ctx.logger.warning(f"{self.path}: cannot store feedback: {exc}")
        return None

    def _judge_result(self, result: Any) -> Status:
        local = {"result": result, "status": "SUCCEEDED"}
        data = self.bb.data
        try:
            ok = True if self.success is None else self.success.holds(data, local)
            if self.store:
                _store(self.store, data, self.bb, local)
        except EvaluationError as exc:
            return self.fail(str(exc))
        return SUCCESS if ok else self.fail(f"{self.action}: {self.success.source!r} is false")  # type: ignore[union-attr]


class TopicCondition(Node):
    """SUCCESS when ``expr`` holds over the latest message of a topic; never RUNNING."""

    NEEDS_ROS = True
    KIND = "condition"
    NEVER_RUNNING = True
    LOCALS = frozenset({"msg"})

    def __init__(self, name: str, topic: str, msg_type: type, expr: Expression, qos: tuple,
                 max_age: float | None) -> None:
        super().__init__(name)
        self.topic, self.msg_type, self.expr, self.qos, self.max_age = topic, msg_type, expr, qos, max_age
        self.last: bool | None = None
        #: An expression over ``msg`` alone has one answer per message: it is judged
        #: once (on arrival or on the first tick after) and reused until the next one,
        #: so ``max(msg.data) < 10`` over a huge array does not cost every tick.
        self.msg_only = expr.names <= self.LOCALS
        self.judged_count = -1  # cache.count of the message ``verdict`` is about
        self.verdict: bool | EvaluationError = False

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.ros = _binding(ctx, self)
        self.data = ctx.blackboard.data
        # state=True: the executor holds a new tree's first tick until a message came.
        self.cache = self.ros.subscription(self.topic, self.msg_type, self.qos, state=True)
        self.cache.listeners.append(self._on_message)

    def unbind(self) -> None:
        if self._on_message in self.cache.listeners:
            self.cache.listeners.remove(self._on_message)

    def _judge(self, msg: Any) -> bool:
        """``expr`` over ``msg`` (the cache's latest); raises EvaluationError."""
        if not self.msg_only:
            return self.expr.holds(self.data, {"msg": msg})
        count = self.cache.count
        if count != self.judged_count:
            try:
                self.verdict = self.expr.holds(self.data, {"msg": msg})
            except EvaluationError as exc:
                self.verdict = exc
            self.judged_count = count
        if isinstance(self.verdict, EvaluationError):
            raise self.verdict
        return self.verdict

    def _holds(self, msg: Any) -> bool:
        try:
            return self._judge(msg)
        except EvaluationError:
            return False

    def _on_message(self, msg: Any) -> None:
        # A message that flips the answer asks for an early tick, so the tree reacts
        # in milliseconds even at a low tick rate.
        if self.last is not None and self._holds(msg) != self.last:
            self.ros.request_tick()

    def tick(self) -> Status:
        cache = self.cache
        msg = cache.msg
        if msg is None:
            self.last = False
            self.reason = f"no message on {self.ros.resolved(self.topic)} yet"
            self.status = FAILURE
            return FAILURE
        if self.max_age is not None:
            age = self.ctx.clock() - cache.stamp
            if age > self.max_age:
                self.last = False
                self.reason = f"last message on {self.ros.resolved(self.topic)} is {age:.2f} s old (max_age {self.max_age:g} s)"
                self.status = FAILURE
                return FAILURE
        try:
            ok = self._judge(msg)
        except EvaluationError as exc:
            self.last = False
            self.reason = str(exc)
            self.status = FAILURE
            return FAILURE
        self.last = ok
        if ok:
            self.reason = None
            self.status = SUCCESS
            return SUCCESS
        self.reason = f"{self.expr.source!r} is false"
        self.status = FAILURE
        return FAILURE

    def details(self) -> str:
        return f"{self.topic}: {self.expr.source}"


class WaitForTopic(RosLeaf):
    """RUNNING until a message that arrives after activation satisfies ``expr``."""

    KIND = "wait_for"
    LOCALS = frozenset({"msg"})

    def __init__(self, name: str, topic: str, msg_type: type, expr: Expression, qos: tuple,
                 timeout: float, store: Mapping[str, Expression]) -> None:
        super().__init__(name)
        self.topic, self.msg_type, self.expr, self.qos = topic, msg_type, expr, qos
        self.timeout, self.store = timeout, dict(store)
        self.armed = False
        self.started = 0.0
        self.matched: Any = None

    def bind(self, ctx: Context) -> None:
        super().bind(ctx)
        self.cache = self.ros.subscription(self.topic, self.msg_type, self.qos)
        self.cache.listeners.append(self._on_message)

    def unbind(self) -> None:
        if self._on_message in self.cache.listeners:
            self.cache.listeners.remove(self._on_message)

    def _on_message(self, msg: Any) -> None:
        if not self.armed or self.matched is not None:
            return
        try:
            ok = self.expr.holds(self.bb.data, {"msg": msg})
        except EvaluationError:
            ok = False
        if ok:
            self.matched = msg
            self.ros.request_tick()

    def on_start(self) -> Status:
        self.armed, self.matched = True, None
        self.started = self.ctx.clock()
        self.ctx.request_tick_at(self.started + self.timeout)
        return RUNNING

    def on_running(self) -> Status:
        if self.matched is not None:
            self.armed = False
            msg, self.matched = self.matched, None
            if self.store:
                try:
                    _store(self.store, self.bb.data, self.bb, {"msg": msg})
                except EvaluationError as exc:
                    return self.fail(str(exc))
            return SUCCESS
        if self._elapsed(self.started) >= self.timeout:
            self.armed = False
            return self.fail(f"no message on {self.ros.resolved(self.topic)} satisfied "
                             f"{self.expr.source!r} within {self.timeout:g} s")
        return RUNNING

    def on_halt(self) -> None:
        self.armed, self.matched = False, None

    def details(self) -> str:
        return f"{self.topic}: {self.expr.source}"

