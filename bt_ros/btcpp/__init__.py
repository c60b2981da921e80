"""BehaviorTree.CPP v4 compatibility: XML trees in, XML trees out (pure engine, no rclpy).

- :mod:`bt_ros.btcpp.mapping`: the table BT.CPP node ID <-> bt_ros kind, with ports;
- :mod:`bt_ros.btcpp.xml_source`: safe XML parsing that keeps every position;
- :mod:`bt_ros.btcpp.importer`: XML -> the document the YAML loader builds;
- :mod:`bt_ros.btcpp.library`: node library files (custom node IDs -> bt_ros leaves).
"""
