"""Test-wide settings.

DDS traffic must stay on this machine and away from other runs: unless the caller
chose otherwise, discovery is limited to localhost and the run gets a ROS domain of
its own (subprocesses inherit both, since they inherit the whole environment).
"""
import os
import tempfile

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 50))  # 10..59; benchmarks use 60..89
if not os.environ.get("HOME") and not os.environ.get("ROS_LOG_DIR"):
    os.environ["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="bt_ros_test_logs_")

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
TREES = os.path.join(REPO, "trees")
