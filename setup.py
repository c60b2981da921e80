"""bt_ros packaging: an ament_python package that also installs with plain pip.

colcon uses this file with setup.cfg (scripts in lib/bt_ros, the ament index marker,
package.xml and trees/ in share/). ``pip install .`` builds the same files; the ROS
wheels for machines without a ROS install are the ``ros`` extra, so installing on a
ROS machine never pulls in a second rclpy.

Two kinds of file can land in lib/bt_ros, and only one of them is installed:

* ``setup.py install`` / ``setup.py develop`` (what colcon runs, plain and with
  ``--symlink-install``) honour setup.cfg's install_scripts / script_dir, so the console
  scripts themselves go to lib/bt_ros, with the shebang of the Python that built them.
* A wheel (``pip install``, ``pip wheel``, ``python -m build``) ignores setup.cfg there:
  pip writes the console scripts to <prefix>/bin. For those builds the small shell
  wrappers in resource/scripts/ go to <prefix>/lib/bt_ros so ``ros2 run bt_ros ...``
  finds them; each runs <prefix>/bin/<name>, i.e. the Python bt_ros was installed into
  (a venv's, even when it is not activated).

The wrappers are left out of the first kind of build so they never overwrite (or, with
``--symlink-install``, collide with) the console scripts of the same names.
"""
import os
import sys

from setuptools import find_packages, setup

PACKAGE = "bt_ros"
# Real path: colcon --symlink-install runs a symlink to this file from build/bt_ros.
HERE = os.path.dirname(os.path.realpath(__file__))
SCRIPTS = ["bt_executor", "bt_lifecycle_executor", "bt_ros", "bt_ros_sim"]  # the console_scripts below
SCRIPTS_TO_LIB_BY_SETUP_CFG = any(arg in ("install", "develop") for arg in sys.argv[1:])


def files_under(top):
    """Every file below HERE/top (paths relative to HERE), grouped by folder, for data_files."""
    out = []
    for root, dirs, files in os.walk(os.path.join(HERE, top)):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d != "__pycache__")
        rel = os.path.relpath(root, HERE)
        picked = sorted(os.path.join(rel, f) for f in files if not f.startswith("."))
        if picked:
            out.append((os.path.join("share", PACKAGE, rel), picked))
    return out


def lib_wrappers():
    if SCRIPTS_TO_LIB_BY_SETUP_CFG:
        return []
    return [("lib/" + PACKAGE, [os.path.join("resource", "scripts", name) for name in SCRIPTS])]


with open(os.path.join(HERE, "README.md"), encoding="utf-8") as readme:
    LONG_DESCRIPTION = readme.read()

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Behavior trees from YAML files, ticked by a ROS 2 (Jazzy) node",
    long_description=LONG_DESCRIPTION,
    long_description_content_type="text/markdown",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=[PACKAGE, PACKAGE + ".*"]),
    package_data={PACKAGE: ["tree.schema.json", "py.typed"], PACKAGE + ".web": ["static/*"],
                  PACKAGE + ".btcpp": ["libraries/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        *lib_wrappers(),
        *files_under("trees"),  # trees/ keeps its layout under share/bt_ros/trees
    ],
    install_requires=["PyYAML>=5.4"],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels, for machines without a ROS install.
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces", "pyzmq"],
        # Action types for the ROS tests (test_msgs/action/Fibonacci).
        "ros-test": ["ros-jazzy-test-msgs"],
        # behaviortreepy (BehaviorTree.CPP 4.8 compiled) is the reference the differential tests compare with.
        # playwright drives Debian's /usr/bin/chromium for the web view tests (it downloads no browser).
        "test": ["pytest>=7", "hypothesis>=6", "jsonschema>=4", "behaviortreepy", "playwright>=1.40"],
        # What .ci/run checks the code with (pinned: new rules must not break a green main).
        "lint": ["ruff==0.17.7", "mypy==2.4.1"],
        "bench": ["py-trees>=2.2", "behaviortreepy"],
    },
    zip_safe=False,  # the trees and tree.schema.json are read as files
    entry_points={
        "console_scripts": [
            "bt_ros = bt_ros.cli:main",
            "bt_executor = bt_ros.ros.executor:main",
            "bt_lifecycle_executor = bt_ros.ros.lifecycle:main",
            "bt_ros_sim = bt_ros.sim.robot:main",
        ],
        # The ROS kinds reach the registry the way teams' own leaves do.
        "bt_ros.leaves": ["ros = bt_ros.ros.kinds:KINDS"],
    },
)
