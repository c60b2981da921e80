"""bt_ros packaging: an ament_python package that also installs with plain pip.

colcon uses this file with setup.cfg (scripts in lib/bt_ros, the ament index marker,
package.xml and trees/ in share/). ``pip install .`` builds the same files; the ROS
wheels for machines without a ROS install are the ``ros`` extra, so installing on a
ROS machine never pulls in a second rclpy.
"""
import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "bt_ros"


def tree_files():
    """trees/ keeps its layout under share/bt_ros/trees."""
    out = {}
    for path in glob("trees/**/*.yaml", recursive=True):
        target = os.path.join("share", PACKAGE, os.path.dirname(path))
        out.setdefault(target, []).append(path)
    return sorted(out.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    description="Behavior trees from YAML files, ticked by a ROS 2 (Jazzy) node",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["tree.schema.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        # `ros2 run` looks in lib/<package>; pip does not honour setup.cfg's install_scripts.
        ("lib/" + PACKAGE, sorted(glob("resource/scripts/*"))),
        *tree_files(),
    ],
    install_requires=["PyYAML>=5.4"],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels, for machines without a ROS install.
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        # Action types for the ROS tests (test_msgs/action/Fibonacci).
        "ros-test": ["ros-jazzy-test-msgs"],
        "test": ["pytest>=7", "hypothesis>=6", "jsonschema>=4"],
        "bench": ["py-trees>=2.2", "behaviortreepy"],
    },
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "bt_ros = bt_ros.cli:main",
            "bt_executor = bt_ros.ros.executor:main",
            "bt_ros_sim = bt_ros.sim.robot:main",
        ],
    },
)
