"""The ``bt_lifecycle_executor`` node: :class:`~bt_ros.ros.executor.BtExecutor` as a
managed (lifecycle) node, brought up the way Nav2 brings up its servers.

It runs the executor's own construction steps, split over the transitions:

- construction (unconfigured): parameters, /diagnostics and ~/tree, ~/start ~/stop
  ~/reload;
- configure: load and validate tree_file, bind it (the tree's publishers,
  subscriptions and clients are created); a tree that fails to load makes configure
  fail and leaves the node unconfigured, with the errors in the log and on /diagnostics;
- activate: start ticking from the root;
- deactivate: halt the tree (goals cancelled, requests withdrawn), stop ticking;
- cleanup: unbind the tree, destroy every entity it created;
- shutdown (from any state): halt first; the program then spins a moment so the
  cancels are answered, and exits.

/diagnostics and ~/tree stay ordinary publishers: they are how the node reports (and
how ``bt_ros list/status/watch`` find executors), so an unconfigured or inactive node
can still be found and says why it does nothing (a failed configure, waiting for
activate). Nothing else needs a lifecycle publisher: the tree's publishers publish
only from ticks (and halts), and nothing ticks unless the node is active.

Why a separate executable instead of a parameter of ``bt_executor``: a plain
``bt_executor`` keeps its behaviour and cost unchanged (no lifecycle services, no
state checks), and a managed node is what ``ros2 lifecycle set`` and Nav2's
lifecycle manager expect to find from start-up on.
"""
from __future__ import annotations

import functools
import sys
import traceback
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from rclpy.node import Node as RosNode
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from bt_ros.ros.executor import (
    CLEANUP_DELAY,
    BtExecutor,
    run_node,
    safe_text,
)
from bt_ros.ros.groot2 import start_groot2
from bt_ros.ros.process import StopOnSignal
from bt_ros.ros.recording_observer import start_recording
from bt_ros.ros.status_report import ERROR, WARN
from bt_ros.status import RUNNING
from bt_ros.tree import Tree

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
#: The state a report sent during a transition describes: the one being entered.
ENTERING = {"configuring": "inactive", "activating": "active", "deactivating": "inactive",
            "cleaningup": "unconfigured", "shuttingdown": "finalized", "errorprocessing": "unconfigured"}
#: Seconds the program keeps spinning after shutdown halted a running tree.
SHUTDOWN_GRACE = 1.0


def _transition(method: Callable[..., Any]) -> Callable[..., Any]:
    """A transition callback that logs what it raised (rclpy would swallow it and
    report only ERROR) and returns ERROR, so on_error puts the node back in order."""

    @functools.wraps(method)
    def guarded(self: LifecycleBtExecutor, state: Any) -> Any:
        try:
            return method(self, state)
        except Exception as exc:  # noqa: BLE001 - must become a lifecycle ERROR, not a lost exception
            where = traceback.extract_tb(exc.__traceback__)[-1:]
            at = f" (at {where[0].filename.rsplit('/', 1)[-1]}:{where[0].lineno})" if where else ""
            self._log.error(f"{method.__name__} raised {type(exc).__name__}: {exc}{at}")
            return TransitionCallbackReturn.ERROR

    return guarded


class LifecycleBtExecutor(LifecycleNodeMixin, BtExecutor):
    """A BtExecutor whose tree is loaded on configure and ticked only while active."""

    def __init__(self, node_name: str = "bt_executor", **kwargs: Any) -> None:
        RosNode.__init__(self, node_name, **kwargs)
        LifecycleNodeMixin.__init__(self)
        self._declare_parameters()
        self._init_state()
        self._create_status()
        self._create_tree_topic()
        self._create_control()
        start_recording(self)  # record_file is read at start, as by bt_executor; it records every activation
        start_groot2(self)  # groot2_port likewise: Groot2 sees the tree from configure on
        #: Why the last configure failed ("" once one succeeded or cleanup ran).
        self._configure_error = ""
        #: Shutdown halted a running tree: the program spins briefly for its cancels.
        self._halted_running = False
        self.publish_status(force=True)

    # -- lifecycle state ----------------------------------------------------------------
    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active', 'finalized' or a transition's label."""
        return str(self._state_machine.current_state[1])

    def _reported_state(self) -> str:
        """The state /diagnostics describes: during a transition, the one it leads to
        (a failing configure leads back to unconfigured)."""
        label = self.lifecycle_state
        if label == "configuring" and self._configure_error:
            return "unconfigured"
        return ENTERING.get(label, label)

    def _refusal(self, what: str) -> str | None:
        """Why ``what`` is refused in this lifecycle state (None while active)."""
        label = self.lifecycle_state
        if label == "active":
            return None
        name = self.get_fully_qualified_name()
        if label == "unconfigured":
            return (f"{what} refused: {name} is unconfigured (lifecycle); configure and activate it first "
                    f"(ros2 lifecycle set {name} configure, then activate)")
        if label == "inactive":
            return f"{what} refused: {name} is inactive (lifecycle); activate it first (ros2 lifecycle set {name} activate)"
        return f"{what} refused: {name} is {label} (lifecycle)"

    # -- transitions --------------------------------------------------------------------
    @_transition
    def on_configure(self, state: Any) -> Any:
        self._configure_error = ""
        self.state.refused = self.state.refused_file = ""
        if not self._load_start_tree():
            self._configure_error = self.state.refused or "tree_file is not set"
            self._log.error(f"configure failed: {self._configure_error}; {self.get_name()} stays unconfigured "
                            "(set tree_file to a tree that loads, then configure again)")
            self._release()
            self.publish_status(force=True)
            return FAILURE
        self._log.info(f"configured with {self.state.tree_file}; activate to run it")
        return super().on_configure(state)

    @_transition
    def on_activate(self, state: Any) -> Any:
        result = super().on_activate(state)
        self._say(self._finish_lines.reset(self.now_wall()))
        st = self.state
        st.running = self.tree is not None
        st.stopped_by = st.last_result = st.error = ""
        self._start_ticking()
        self._log.info(f"active: ticking {st.tree_file}")
        self.request_tick()
        self.publish_status(force=True)
        return result

    @_transition
    def on_deactivate(self, state: Any) -> Any:
        self._say(self._finish_lines.reset(self.now_wall()))
        running = sum(1 for n in self.tree.nodes if n.status is RUNNING) if self.tree is not None else 0
        self.halt("by deactivate")
        self._stop_ticking()
        self._log.info(f"inactive: halted {running} running node(s); activate to run the tree again")
        return super().on_deactivate(state)

    @_transition
    def on_cleanup(self, state: Any) -> Any:
        self._release()
        self._configure_error = ""
        self._log.info(f"cleaned up: the tree is unbound, its ROS entities go in {CLEANUP_DELAY:g} s; configure loads tree_file again")
        self.publish_status(force=True)
        return super().on_cleanup(state)

    @_transition
    def on_shutdown(self, state: Any) -> Any:
        running = sum(1 for n in self.tree.nodes if n.status is RUNNING) if self.tree is not None else 0
        self._log.info(f"shutting down from {state.label}: halting {running} running node(s)")
        self._halt_for_shutdown()
        return super().on_shutdown(state)

    def on_error(self, state: Any) -> Any:
        """A transition raised: halt and drop everything, back to unconfigured."""
        try:
            self._halt_for_shutdown()
            self._release()
        except Exception as exc:  # noqa: BLE001
            self._log.error(f"cleaning up after a failed transition raised {type(exc).__name__}: {exc}")
        self.publish_status(force=True)
        return SUCCESS

    def _halt_for_shutdown(self) -> None:
        self._halted_running = self._halted_running or (self.tree is not None and self.tree.root.status is RUNNING)
        self.slot.abandon_all()
        if self.tree is not None:
            self.halt("for shutdown")
        self._stop_ticking()

    def _release(self) -> None:
        """Back to the unconfigured state: no tree, none of its entities."""
        self._stop_ticking()
        self._drop_tree(linger=True)  # a goal acknowledged after the halt still gets its cancel
        st = self.state
        st.running, st.tree_file, st.loaded_at, st.stopped_by, st.waiting = False, "", 0.0, "", ""

    # -- executor steps, as a managed node does them ------------------------------------
    def _autostart(self) -> bool:
        # Activate starts the tree; a tree loaded while active follows autostart.
        return self.lifecycle_state == "active" and bool(self._param("autostart"))

    def _idle_note(self) -> str:
        return "waiting for ~/start" if self.lifecycle_state == "active" else "waiting for activate"

    def _headline(self, tree: Tree | None) -> tuple[bytes, str]:
        level, message = super()._headline(tree)
        label = self._reported_state()
        if label == "active":
            return level, message
        if label == "unconfigured":
            if self._configure_error:
                return ERROR, safe_text(f"unconfigured: configure failed: {self._configure_error}")
            return WARN, "unconfigured: waiting for configure"
        if label == "inactive":
            refused = f"; refused a new tree: {self.state.refused}" if self.state.refused else ""
            last = f" (last run: {self.state.last_result})" if self.state.last_result else ""
            return WARN, safe_text(f"inactive: {self.state.tree_file} loaded, waiting for activate{last}{refused}")
        return level, f"{label}: {message}"

    def _diagnostic_values(self, tree: Tree | None) -> list[tuple[str, str]]:
        return [("lifecycle_state", self._reported_state()), *super()._diagnostic_values(tree)]

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Unconfigured: a new tree_file is checked (name, allowed directories, size) and
        kept for configure to load. Inactive or active: loaded at once, as by bt_executor
        (an inactive node runs it on activate)."""
        if self.lifecycle_state != "unconfigured":
            return super()._on_set_parameters(params)
        for param in params:
            if param.name == "tree_file" and param.value:
                problem = self.slot.check(param.value)
                if problem is not None:
                    return SetParametersResult(successful=False, reason=safe_text(f"tree_file {param.value!r}: {problem}"))
        return super()._on_set_parameters([p for p in params if p.name != "tree_file"])

    # -- control services ---------------------------------------------------------------
    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        refusal = self._refusal("~/start")
        if refusal is not None:
            response.success, response.message = False, refusal
            return response
        return super()._srv_start(request, response)

    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        refusal = self._refusal("~/stop")
        if refusal is not None:
            response.success, response.message = False, refusal + (": nothing is ticking" if self.lifecycle_state == "inactive" else "")
            return response
        return super()._srv_stop(request, response)

    def _srv_reload(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.lifecycle_state == "unconfigured":
            response.success, response.message = False, safe_text(self._refusal("~/reload") or "")
            return response
        return super()._srv_reload(request, response)  # inactive: loads it; it runs on activate

    # -- the end --------------------------------------------------------------------------
    def shutdown_tree(self, executor: Any, grace: float = SHUTDOWN_GRACE) -> None:
        """Take the shutdown transition if nobody did (a signal), spin a moment so the
        halted tree's cancels are answered, then drop the tree."""
        if self.lifecycle_state != "finalized":
            try:
                self.trigger_shutdown()
            except Exception as exc:  # noqa: BLE001 - in a transition already: halt by hand
                self._log.error(f"shutdown transition failed ({type(exc).__name__}: {exc}); halting the tree")
                self._halt_for_shutdown()
        try:
            if self._halted_running:
                self.spin_for(executor, grace)
        finally:
            self._drop_tree()
            self.observers.notify("close")


class _StopOrFinalized:
    """``requested`` once a signal came or the node reached the finalized state."""

    def __init__(self, stop: StopOnSignal, node: LifecycleBtExecutor) -> None:
        self._stop, self._node = stop, node

    @property
    def requested(self) -> bool:
        return self._stop.requested or self._node.lifecycle_state == "finalized"


USAGE = """usage: bt_lifecycle_executor --ros-args -p tree_file:=TREE.yaml [-p NAME:=VALUE ...] [--params-file FILE]

bt_executor as a managed (lifecycle) node (also: ros2 run bt_ros bt_lifecycle_executor ...). It starts
unconfigured; bring it up with:
  ros2 lifecycle set /bt_executor configure    # load and validate tree_file (fails: stays unconfigured)
  ros2 lifecycle set /bt_executor activate     # tick; deactivate halts the tree, cleanup drops it
Parameters and topics are bt_executor's (bt_executor --help); autostart applies only to trees loaded while
active. ~/start and ~/stop answer only while active; ~/reload and tree_file load a new tree while inactive or
active (unconfigured: tree_file is kept for configure). Reaching finalized (shutdown) ends the program."""


def main(args: list[str] | None = None) -> int:
    """Console script ``bt_lifecycle_executor``; exit status as ``bt_executor``'s (0 after
    a signal or the shutdown transition, 2 for bad arguments or parameters)."""
    return run_node(args if args is not None else sys.argv, "bt_lifecycle_executor", USAGE, LifecycleBtExecutor,
                    stop_when=_StopOrFinalized, after_halt="finalized: exiting")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
