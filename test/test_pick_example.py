"""The seed's pick example against a robot whose services live in the test:
without the pre-grasp check the first, slightly-off approach makes the grasp fail;
with the pre-grasp correction subtree inserted, the tree re-approaches and succeeds."""
from __future__ import annotations

import os

from std_srvs.srv import Trigger

from bt_ros import FAILURE, RUNNING, SUCCESS

from conftest import TREES
from ros_helpers import RosHarness


class Robot:
    """Trigger services that keep a log; the first approach misses the pre-grasp pose."""

    def __init__(self, node, misses: int = 1) -> None:
        self.log: list[str] = []
        self.approaches = 0
        self.misses = misses
        self.in_pregrasp = False
        for name in ("move_to_object", "gripper/close", "move_home", "check_pregrasp"):
            node.create_service(Trigger, name, self._handler(name))

    def _handler(self, name: str):
        def handle(_request, response):
            self.log.append(name)
            if name == "move_to_object":
                self.approaches += 1
                self.in_pregrasp = self.approaches > self.misses
                response.success = True
            elif name == "check_pregrasp":
                response.success = self.in_pregrasp
                response.message = "" if self.in_pregrasp else "hand 3 cm off the pre-grasp pose"
            elif name == "gripper/close":
                response.success = self.in_pregrasp
                response.message = "" if self.in_pregrasp else "grasp failed: object not between the fingers"
            else:
                response.success = True
            return response
        return handle


def run(tree_name: str, misses: int):
    with open(os.path.join(TREES, tree_name)) as f:
        text = f.read()
    with RosHarness(text, tick_rate_hz=20.0) as h:
        robot = Robot(h.peer, misses)
        h.spin_until(lambda: h.tree.tick_count > 0 and h.tree.root.status is not RUNNING, timeout=15)
        return h.tree.root.status, robot.log, h.tree.failure(), h.tree.statuses()


def test_the_plain_pick_tree_succeeds_when_the_approach_is_good():
    status, log, _, _ = run("pick.yaml", misses=0)
    assert status is SUCCESS
    assert log == ["move_to_object", "gripper/close", "move_home"]


def test_the_plain_pick_tree_fails_at_the_grasp_after_a_bad_approach():
    status, log, failure, statuses = run("pick.yaml", misses=1)
    assert status is FAILURE
    assert log == ["move_to_object", "gripper/close"]
    assert failure == ("pick/close_gripper", "gripper/close: response.success is false (grasp failed: object not between the fingers)")
    assert statuses["pick/move_home"].name == "IDLE"


def test_the_pregrasp_correction_re_approaches_and_then_grasps():
    status, log, _, statuses = run("pick_pregrasp.yaml", misses=1)
    assert status is SUCCESS
    assert log == ["move_to_object", "check_pregrasp", "move_to_object", "check_pregrasp",
                   "gripper/close", "move_home"]
    assert statuses["pick/ensure_pregrasp/pregrasp/correct/approach_again"] is SUCCESS


def test_the_pregrasp_correction_skips_the_correction_when_the_pose_is_already_good():
    status, log, _, statuses = run("pick_pregrasp.yaml", misses=0)
    assert status is SUCCESS
    assert log == ["move_to_object", "check_pregrasp", "gripper/close", "move_home"]
    assert statuses["pick/ensure_pregrasp/pregrasp/correct"].name == "IDLE"


def test_the_pregrasp_correction_gives_up_after_three_attempts():
    status, log, failure, _ = run("pick_pregrasp.yaml", misses=10)
    assert status is FAILURE
    assert log.count("move_to_object") == 4 and "gripper/close" not in log
    assert failure[0] == "pick/ensure_pregrasp"
    assert failure[1] == "all 3 attempts failed"
