"""The executor benchmark's generated trees, in a module that imports nothing from ROS.

bench_executor.py ticks them in a real bt_executor; bench_tick_mix.py and
bench_recording.py tick them in-process, with the ROS ``tick`` leaf swapped for
``always_success`` (``tick_leaf=PURE_TICK_LEAF``), so all three time the same trees.
"""
from __future__ import annotations

#: The leaf that publishes std_msgs/Empty on ``tick`` (bench_executor's probe counts them).
ROS_TICK_LEAF = "action: {name: tick, topic: tick, type: std_msgs/msg/Empty}"
#: The same place in the tree without ROS.
PURE_TICK_LEAF = "always_success: {name: tick}"


def generated_tree(n_nodes: int, shape: str = "repeat", tick_leaf: str = ROS_TICK_LEAF) -> str:
    """A tree of n_nodes nodes (n_nodes >= 4) whose every node is ticked on every tick.

    repeat:   repeat(count -1) -> sequence -> [tick publisher, then check "x > 0" /
              always_success / set {y: "x + 1"} in turn]. The repeat's run counter
              changes on every tick, so the ~/tree snapshot changes on every tick.
    reactive: reactive_sequence -> [tick publisher, the same mix, wait 10^6 s]. The
              root stays RUNNING and re-ticks every child; nothing in the ~/tree
              snapshot changes from tick to tick.
    """
    cycle = ('check: "x > 0"', "always_success: {}", 'set: {values: {y: "x + 1"}}')
    if shape == "repeat":
        head = ["  repeat:", "    name: forever", "    count: -1", "    child:",
                "      sequence:", "        name: body", "        children:"]
        indent, fillers, tail = "          - ", n_nodes - 3, []
    elif shape == "reactive":
        head = ["  reactive_sequence:", "    name: guarded", "    children:"]
        indent, fillers, tail = "      - ", n_nodes - 3, ["wait: {name: forever, seconds: 1000000}"]
    else:
        raise ValueError(shape)
    lines = ["blackboard: {x: 1, y: 0}", "root:", *head, indent + tick_leaf]
    lines += [indent + cycle[i % 3] for i in range(fillers)]
    lines += [indent + t for t in tail]
    return "\n".join(lines) + "\n"
