"""bt_ros: behavior trees from YAML files, ticked by a ROS 2 node.

The engine (this package's top-level modules) is pure Python and imports nothing
from rclpy; the ROS glue lives in :mod:`bt_ros.ros`.
"""
from bt_ros.blackboard import Blackboard
from bt_ros.clock import ManualClock
from bt_ros.diagnostics import Diagnostic, TreeLoadError
from bt_ros.fields import Field
from bt_ros.loader import load_file, load_string
from bt_ros.node import Context, Control, Decorator, Leaf, Node
from bt_ros.spec import Category, NodeKind, Problem
from bt_ros.status import FAILURE, IDLE, RUNNING, SUCCESS, Status
from bt_ros.tree import Tree

__version__ = "0.1.0"

__all__ = [
    "Blackboard",
    "Category",
    "Context",
    "Control",
    "Decorator",
    "Diagnostic",
    "FAILURE",
    "Field",
    "IDLE",
    "Leaf",
    "ManualClock",
    "Node",
    "NodeKind",
    "Problem",
    "RUNNING",
    "SUCCESS",
    "Status",
    "Tree",
    "TreeLoadError",
    "load_file",
    "load_string",
]
