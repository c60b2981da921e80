"""ROS interface types by name, and message values checked and built from tree-file data."""
from __future__ import annotations

import array
import math
import os
import subprocess
import sys

import numpy
import pytest
from geometry_msgs.msg import Point, Pose, PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import BatteryState, CameraInfo
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger
from test_msgs import message_fixtures
from test_msgs.action import Fibonacci
from test_msgs.msg import Arrays, BasicTypes, BoundedPlainSequences, BoundedSequences, Strings, UnboundedSequences

from bt_ros.ros.interfaces import (
    FieldInfo,
    InterfaceError,
    build_message,
    check_values,
    describe_type,
    fields_of,
    format_path,
    import_interface,
)


class Placeholder:
    """Stands for a value known only at run time (like a compiled template)."""

    is_constant = False


LATER = Placeholder()


def error_of(call, *args) -> InterfaceError:
    with pytest.raises(InterfaceError) as info:
        call(*args)
    return info.value


# --------------------------------------------------------------------------- import_interface


@pytest.mark.parametrize(
    ("name", "kind", "expected"),
    [
        ("std_msgs/msg/String", "msg", String),
        ("std_srvs/srv/Trigger", "srv", Trigger),
        ("test_msgs/action/Fibonacci", "action", Fibonacci),
        ("sensor_msgs/msg/BatteryState", "msg", BatteryState),
        ("geometry_msgs/msg/PoseStamped", "msg", PoseStamped),
        ("nav_msgs/msg/Path", "msg", Path),
    ],
)
def test_a_full_interface_name_imports_the_generated_class(name, kind, expected):
    assert import_interface(name, kind) is expected


def test_a_name_without_the_kind_gets_the_kind_added():
    assert import_interface("std_msgs/String", "msg") is String
    assert import_interface("std_srvs/Trigger", "srv") is Trigger
    assert import_interface("test_msgs/Fibonacci", "action") is Fibonacci


def test_surrounding_whitespace_in_a_name_is_ignored():
    assert import_interface("  std_msgs/msg/String ", "msg") is String


def test_imports_are_cached_and_return_the_same_class():
    assert import_interface("geometry_msgs/msg/Pose", "msg") is import_interface("geometry_msgs/Pose", "msg")


def test_service_and_action_classes_have_their_parts():
    trigger = import_interface("std_srvs/srv/Trigger", "srv")
    assert fields_of(trigger.Response).keys() == {"success", "message"}
    fibonacci = import_interface("test_msgs/action/Fibonacci", "action")
    assert list(fields_of(fibonacci.Goal)) == ["order"]
    assert list(fields_of(fibonacci.Feedback)) == ["sequence"]


@pytest.mark.parametrize("name", ["std_msgs", "String", "a/b/c/d", "std_msgs/msg/", "/msg/String", "std msgs/String", ""])
def test_a_malformed_name_says_what_shape_is_expected(name):
    error = error_of(import_interface, name, "msg")
    assert "expected pkg/msg/Type" in error.message
    assert error.path == ()


def test_a_malformed_service_name_shows_the_service_shape():
    assert "expected pkg/srv/Type" in error_of(import_interface, "std_srvs", "srv").message


def test_an_unknown_middle_part_is_malformed():
    error = error_of(import_interface, "std_msgs/msgs/String", "msg")
    assert "expected pkg/msg/Type" in error.message
    assert "'msgs'" in error.message


def test_a_service_name_where_a_message_is_expected_names_both_kinds():
    error = error_of(import_interface, "std_srvs/srv/Trigger", "msg")
    assert error.message == "'std_srvs/srv/Trigger' is a service type, expected a message type (pkg/msg/Type)"
    assert error.path == ()


def test_a_message_name_where_an_action_is_expected_names_both_kinds():
    error = error_of(import_interface, "std_msgs/msg/String", "action")
    assert error.message == "'std_msgs/msg/String' is a message type, expected an action type (pkg/action/Type)"


def test_a_short_name_of_the_wrong_kind_is_found_in_the_other_kinds():
    error = error_of(import_interface, "std_srvs/Trigger", "msg")
    assert error.message == "'std_srvs/Trigger' is a service type, expected a message type (pkg/msg/Type)"
    error = error_of(import_interface, "test_msgs/Fibonacci", "srv")
    assert error.message == "'test_msgs/Fibonacci' is an action type, expected a service type (pkg/srv/Type)"


def test_an_unknown_package_suggests_a_close_installed_one():
    error = error_of(import_interface, "std_msg/msg/String", "msg")
    assert error.message == "no ROS interface package 'std_msg' (did you mean 'std_msgs'?)"
    assert error.path == ()


def test_an_unknown_package_with_nothing_close_has_no_suggestion():
    error = error_of(import_interface, "zzqx_nothing/msg/String", "msg")
    assert error.message == "no ROS interface package 'zzqx_nothing'"


def test_a_python_package_that_is_not_an_interface_package_is_unknown():
    error = error_of(import_interface, "os/msg/Path", "msg")
    assert error.message == "no ROS interface package 'os'"
    assert error_of(import_interface, "pytest/msg/X", "msg").message.startswith("no ROS interface package")


def test_an_unknown_type_suggests_a_close_one_of_the_package():
    error = error_of(import_interface, "std_msgs/msg/Strin", "msg")
    assert error.message == "std_msgs/msg/Strin is not a message type of std_msgs (did you mean 'String'?)"
    assert error.path == ()


def test_the_type_suggestion_ignores_case():
    error = error_of(import_interface, "sensor_msgs/msg/batterystate", "msg")
    assert error.message.endswith("(did you mean 'BatteryState'?)")


def test_an_unknown_type_with_nothing_close_has_no_suggestion():
    error = error_of(import_interface, "std_msgs/msg/Qwxyz", "msg")
    assert error.message == "std_msgs/msg/Qwxyz is not a message type of std_msgs"


def test_a_package_without_types_of_that_kind_says_so():
    error = error_of(import_interface, "std_msgs/srv/Trigger", "srv")
    assert error.message == "std_msgs/srv/Trigger is not a service type of std_msgs (std_msgs has no service types)"


def test_private_module_names_are_not_type_names():
    error = error_of(import_interface, "std_msgs/msg/_string", "msg")
    assert "expected pkg/msg/Type" in error.message


def test_a_bad_kind_argument_is_an_interface_error():
    assert "'msg', 'srv' or 'action'" in error_of(import_interface, "std_msgs/msg/String", "message").message


def test_a_non_string_name_is_an_interface_error():
    assert "must be a string" in error_of(import_interface, 42, "msg").message


def test_packages_listed_on_the_ament_prefix_path_are_suggested(tmp_path, monkeypatch):
    index = tmp_path / "share" / "ament_index" / "resource_index" / "rosidl_interfaces"
    index.mkdir(parents=True)
    (index / "my_robot_msgs").write_text("msg/Status.idl\nmsg/Status.msg\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    error = error_of(import_interface, "my_robot_msg/msg/Status", "msg")
    assert error.message == "no ROS interface package 'my_robot_msg' (did you mean 'my_robot_msgs'?)"
    error = error_of(import_interface, "my_robot_msgs/msg/Status", "msg")  # indexed, but no Python module
    assert "listed in the ament index but cannot be imported" in error.message


def test_describe_type_gives_the_full_interface_name():
    assert describe_type(PoseStamped) == "geometry_msgs/msg/PoseStamped"
    assert describe_type(PoseStamped()) == "geometry_msgs/msg/PoseStamped"
    assert describe_type(Trigger) == "std_srvs/srv/Trigger"
    assert describe_type(Trigger.Request) == "std_srvs/srv/Trigger_Request"
    assert describe_type(Fibonacci.Goal) == "test_msgs/action/Fibonacci_Goal"


def test_the_module_does_not_import_rclpy():
    code = "import sys, bt_ros.ros.interfaces as i; i.import_interface('std_msgs/msg/String', 'msg'); print('rclpy' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert result.stdout.strip() == "False"


# --------------------------------------------------------------------------- fields_of


def test_fields_of_a_nested_message_field():
    info = fields_of(PoseStamped)["pose"]
    assert isinstance(info, FieldInfo)
    assert info.is_message and info.message_type is Pose
    assert not info.is_sequence and not info.is_array and info.container is None
    assert info.type_name == "geometry_msgs/msg/Pose"


def test_fields_of_basic_fields_use_ros_type_names():
    fields = fields_of(BasicTypes)
    assert fields["float64_value"].basic_type == "float64"
    assert fields["float32_value"].basic_type == "float32"
    assert fields["bool_value"].basic_type == "boolean"
    assert fields["byte_value"].basic_type == "byte"
    assert fields["byte_value"].element_kind == "byte"
    assert fields["uint8_value"].basic_type == "uint8"
    assert fields["uint8_value"].value_range == (0, 255)
    assert fields["int32_value"].element_kind == "integer"
    assert fields["float64_value"].element_kind == "float"
    assert not fields["float64_value"].is_message and fields["float64_value"].message_type is None
    assert fields_of(String)["data"].basic_type == "string"


def test_fields_of_arrays_and_sequences_tell_their_sizes():
    camera = fields_of(CameraInfo)
    assert camera["k"].is_array and camera["k"].fixed_size == 9 and camera["k"].max_size == 9
    assert camera["k"].type_name == "float64[9]"
    assert camera["d"].is_sequence and camera["d"].max_size is None and camera["d"].fixed_size is None
    assert camera["d"].type_name == "float64[]"
    bounded = fields_of(BoundedSequences)["int32_values"]
    assert bounded.is_sequence and bounded.container == "bounded_sequence" and bounded.max_size == 3
    assert bounded.type_name == "int32[<=3]"
    poses = fields_of(Path)["poses"]
    assert poses.is_sequence and poses.is_message and poses.message_type is PoseStamped
    assert poses.type_name == "geometry_msgs/msg/PoseStamped[]"


def test_fields_of_bounded_strings_tell_their_bound():
    info = fields_of(Strings)["bounded_string_value"]
    assert info.string_max_size == 22 and info.type_name == "string<=22"
    assert fields_of(Strings)["string_value"].string_max_size is None


def test_fields_of_keeps_declaration_order_and_returns_a_copy():
    fields = fields_of(Point)
    assert list(fields) == ["x", "y", "z"]
    fields.clear()
    assert list(fields_of(Point)) == ["x", "y", "z"]


def test_fields_of_action_parts_resolve_their_nested_types():
    send_goal = Fibonacci.Impl.SendGoalService.Request
    assert fields_of(send_goal)["goal"].message_type is Fibonacci.Goal


def test_fields_of_a_service_class_says_to_use_its_parts():
    assert "use its Request or Response" in error_of(fields_of, Trigger).message
    assert "use its Goal, Result or Feedback" in error_of(check_values, Fibonacci, {}).message
    assert "is not a ROS message type" in error_of(fields_of, dict).message


# --------------------------------------------------------------------------- check_values


def test_check_values_accepts_nested_pose_stamped_values():
    check_values(PoseStamped, {"header": {"frame_id": "map"}, "pose": {"position": {"x": 1, "y": 2.5}}})
    check_values(PoseStamped, {})
    check_values(PoseStamped, None)


def test_check_values_accepts_a_list_of_dicts_for_a_sequence_of_messages():
    check_values(Path, {"header": {"frame_id": "map"}, "poses": [{"pose": {"position": {"x": 1}}}, {}]})


def test_check_values_accepts_common_message_values():
    check_values(BatteryState, {"percentage": 0.5, "voltage": 12, "present": True})
    check_values(UInt8MultiArray, {"data": [0, 1, 255]})
    check_values(UInt8MultiArray, {"data": b"\x00\xff"})
    check_values(CameraInfo, {"d": [0.1, 0, -0.2], "k": [1, 0, 0, 0, 1, 0, 0, 0, 1]})


def test_check_values_accepts_a_message_instance_for_a_message_field():
    check_values(PoseStamped, {"pose": Pose()})
    check_values(PoseStamped, PoseStamped())
    check_values(Path, {"poses": [PoseStamped(), {"header": {"frame_id": "a"}}]})


def test_an_unknown_field_name_suggests_and_lists_the_fields():
    error = error_of(check_values, PoseStamped, {"pose": {"positon": {"x": 1}}})
    assert error.path == ("pose", "positon")
    assert "geometry_msgs/msg/Pose has no field 'positon' (did you mean 'position'?)" in error.message
    assert "position, orientation" in error.message


def test_an_unknown_field_name_deep_in_a_sequence_has_the_full_path():
    error = error_of(check_values, Path, {"poses": [{}, {}, {"header": {"frame": "map"}}]})
    assert error.path == ("poses", 2, "header", "frame")
    assert "(did you mean 'frame_id'?)" in error.message
    assert str(error).startswith("poses[2].header.frame: ")


def test_a_dict_for_a_basic_field_is_an_error():
    error = error_of(check_values, PoseStamped, {"pose": {"position": {"x": {"value": 1}}}})
    assert error.path == ("pose", "position", "x")
    assert "float64" in error.message and "not a message" in error.message


def test_a_non_dict_for_a_message_field_is_an_error():
    error = error_of(check_values, PoseStamped, {"pose": {"position": 3}})
    assert error.path == ("pose", "position")
    assert "expected geometry_msgs/msg/Point (a mapping of its fields: x, y, z), got 3 (an integer)" == error.message


def test_a_non_dict_for_the_whole_message_is_an_error_at_the_root():
    error = error_of(check_values, PoseStamped, [1, 2])
    assert error.path == ()
    assert "expected geometry_msgs/msg/PoseStamped" in error.message


def test_a_wrong_message_instance_for_a_message_field_is_an_error():
    error = error_of(check_values, PoseStamped, {"pose": Point()})
    assert error.path == ("pose",)
    assert "a geometry_msgs/msg/Point message" in error.message


def test_a_list_for_a_single_value_field_is_an_error():
    error = error_of(check_values, PoseStamped, {"header": {"frame_id": ["map"]}})
    assert error.path == ("header", "frame_id")
    assert "not a list" in error.message


def test_a_non_list_for_a_sequence_is_an_error():
    error = error_of(check_values, Path, {"poses": {"header": {}}})
    assert error.path == ("poses",)
    assert "expected geometry_msgs/msg/PoseStamped[] (a list)" in error.message
    error = error_of(check_values, CameraInfo, {"d": "0.1 0.2"})
    assert error.path == ("d",)
    assert "expected float64[] (a list), got '0.1 0.2' (a string)" == error.message
    error = error_of(check_values, CameraInfo, {"d": 0.5})
    assert error.path == ("d",)


def test_a_fixed_size_array_needs_exactly_its_size():
    error = error_of(check_values, CameraInfo, {"k": [1, 0, 0]})
    assert error.path == ("k",)
    assert error.message == "expected exactly 9 items for float64[9], got 3"
    check_values(CameraInfo, {"d": [1.0] * 14})  # d is unbounded


def test_a_bounded_sequence_may_not_be_longer_than_its_bound():
    check_values(BoundedSequences, {"int32_values": [1, 2, 3], "string_values": []})
    error = error_of(check_values, BoundedSequences, {"int32_values": [1, 2, 3, 4]})
    assert error.path == ("int32_values",)
    assert error.message == "int32[<=3] allows at most 3 items, got 4"
    error = error_of(check_values, BoundedPlainSequences, {"uint8_values": b"abcd"})
    assert error.path == ("uint8_values",)


def test_a_bounded_sequence_of_messages_checks_length_and_elements():
    error = error_of(check_values, BoundedSequences, {"basic_types_values": [{}, {}, {}, {}]})
    assert error.path == ("basic_types_values",)
    error = error_of(check_values, BoundedSequences, {"basic_types_values": [{}, {"int8_value": 200}]})
    assert error.path == ("basic_types_values", 1, "int8_value")
    assert error.message == "200 is out of range for int8 (-128 to 127)"


def test_a_bounded_string_may_not_be_longer_than_its_bound():
    check_values(Strings, {"bounded_string_value": "x" * 22})
    error = error_of(check_values, Strings, {"bounded_string_value": "x" * 23})
    assert error.path == ("bounded_string_value",)
    assert "string<=22 allows at most 22 characters, got 23" in error.message


def test_strings_inside_a_sequence_are_checked_per_element():
    check_values(BoundedSequences, {"string_values": ["a", "b"]})
    error = error_of(check_values, BoundedSequences, {"string_values": ["a", 5]})
    assert error.path == ("string_values", 1)
    assert error.message == "expected string (a string), got 5 (an integer)"


@pytest.mark.parametrize(
    ("values", "path", "text"),
    [
        ({"float64_value": "fast"}, ("float64_value",), "expected float64 (a number), got 'fast' (a string)"),
        ({"int32_value": 1.5}, ("int32_value",), "expected int32 (an integer), got 1.5 (a float)"),
        ({"int32_value": 2.0}, ("int32_value",), "expected int32 (an integer), got 2.0 (a float)"),
        ({"float64_value": True}, ("float64_value",), "expected float64 (a number), got true (a boolean)"),
        ({"int64_value": False}, ("int64_value",), "expected int64 (an integer), got false (a boolean)"),
        ({"uint8_value": 300}, ("uint8_value",), "300 is out of range for uint8 (0 to 255)"),
        ({"uint8_value": -1}, ("uint8_value",), "-1 is out of range for uint8 (0 to 255)"),
        ({"uint64_value": 2 ** 64}, ("uint64_value",), "18446744073709551616 is out of range for uint64 (0 to 18446744073709551615)"),
        ({"bool_value": 1}, ("bool_value",), "expected boolean (true or false), got 1 (an integer)"),
        ({"bool_value": "yes"}, ("bool_value",), "expected boolean (true or false), got 'yes' (a string)"),
        ({"byte_value": 256}, ("byte_value",), "256 is out of range for byte (0 to 255)"),
        ({"byte_value": "a"}, ("byte_value",), "expected byte (an integer from 0 to 255), got 'a' (a string)"),
        ({"float32_value": 1e39}, ("float32_value",), "1e+39 is out of range for float32 (at most 3.40282e+38 in size)"),
        ({"float64_value": None}, ("float64_value",), "expected float64 (a number), got null"),
    ],
)
def test_a_wrong_basic_value_is_an_error_naming_the_expected_type(values, path, text):
    error = error_of(check_values, BasicTypes, values)
    assert error.path == path
    assert error.message == text


def test_a_string_field_does_not_take_a_number():
    error = error_of(check_values, String, {"data": 5})
    assert error.path == ("data",)
    assert error.message == "expected string (a string), got 5 (an integer)"


def test_ints_are_fine_for_float_fields_and_special_floats_pass():
    check_values(BasicTypes, {"float64_value": 3, "float32_value": -2})
    check_values(BasicTypes, {"float64_value": math.inf, "float32_value": math.nan})
    check_values(BasicTypes, {"int32_value": numpy.int32(4), "float64_value": numpy.float32(0.5)})


def test_a_wrong_element_of_a_basic_sequence_is_an_error_with_its_index():
    error = error_of(check_values, UInt8MultiArray, {"data": [1, 2, 256]})
    assert error.path == ("data", 2)
    assert error.message == "256 is out of range for uint8 (0 to 255)"
    error = error_of(check_values, CameraInfo, {"d": [0.1, "x"]})
    assert error.path == ("d", 1)
    error = error_of(check_values, CameraInfo, {"d": [[0.1]]})
    assert error.path == ("d", 0)


def test_a_non_string_key_is_an_error():
    error = error_of(check_values, Point, {1: 2})
    assert error.path == (1,)
    assert "field names must be strings" in error.message


def test_placeholders_are_not_type_checked():
    check_values(PoseStamped, {"header": {"frame_id": LATER}, "pose": {"position": {"x": LATER, "y": 2}}})
    check_values(PoseStamped, {"pose": LATER})
    check_values(PoseStamped, LATER)
    check_values(Path, {"poses": LATER})
    check_values(Path, {"poses": [LATER, {"pose": LATER}]})
    check_values(CameraInfo, {"k": [LATER, 0, 0, 0, 1, 0, 0, 0, 1], "d": LATER})


def test_a_placeholder_under_an_unknown_field_name_is_still_an_error():
    error = error_of(check_values, PoseStamped, {"pose": {"position": {"w": LATER}}})
    assert error.path == ("pose", "position", "w")
    assert "has no field 'w'" in error.message


def test_placeholders_do_not_hide_other_errors():
    error = error_of(check_values, CameraInfo, {"k": [LATER, LATER]})
    assert error.message == "expected exactly 9 items for float64[9], got 2"
    error = error_of(check_values, Point, {"x": LATER, "y": "north"})
    assert error.path == ("y",)


def test_only_objects_whose_is_constant_is_false_are_placeholders():
    class Constant:
        is_constant = True

    error = error_of(check_values, Point, {"x": Constant()})
    assert error.path == ("x",)


def test_check_values_prefixes_the_given_path():
    error = error_of(check_values, Point, {"x": "a"}, ("goal", "target"))
    assert error.path == ("goal", "target", "x")


def test_check_values_works_on_service_and_action_parts():
    check_values(Trigger.Request, {})
    check_values(Fibonacci.Goal, {"order": 10})
    error = error_of(check_values, Fibonacci.Goal, {"order": "ten"})
    assert error.path == ("order",)
    error = error_of(check_values, Fibonacci.Goal, {"ordr": 10})
    assert "(did you mean 'order'?)" in error.message


# --------------------------------------------------------------------------- build_message


def test_build_message_fills_nested_messages():
    msg = build_message(PoseStamped, {"header": {"frame_id": "map"}, "pose": {"position": {"x": 1, "y": 2.5}}})
    assert isinstance(msg, PoseStamped)
    assert msg.header.frame_id == "map"
    assert msg.pose.position.x == 1.0 and isinstance(msg.pose.position.x, float)
    assert msg.pose.position.y == 2.5
    assert msg.pose.orientation.w == 1.0  # defaults stay


def test_build_message_with_no_values_gives_the_defaults():
    assert build_message(PoseStamped, None) == PoseStamped()
    assert build_message(PoseStamped, {}) == PoseStamped()


def test_build_message_fills_a_sequence_of_messages_from_dicts():
    msg = build_message(Path, {"poses": [{"pose": {"position": {"x": 1}}}, {"header": {"frame_id": "b"}}]})
    assert len(msg.poses) == 2
    assert all(isinstance(pose, PoseStamped) for pose in msg.poses)
    assert msg.poses[0].pose.position.x == 1.0
    assert msg.poses[1].header.frame_id == "b"


def test_build_message_fills_common_messages():
    battery = build_message(BatteryState, {"percentage": 1, "present": True})
    assert battery.percentage == 1.0 and battery.present is True
    data = build_message(UInt8MultiArray, {"data": [0, 7, 255]})
    assert list(data.data) == [0, 7, 255]
    raw = build_message(UInt8MultiArray, {"data": b"\x01\x02"})
    assert list(raw.data) == [1, 2]
    camera = build_message(CameraInfo, {"d": [1, 2], "k": [1, 0, 0, 0, 1, 0, 0, 0, 1]})
    assert list(camera.d) == [1.0, 2.0]
    assert camera.k.tolist() == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]


def test_build_message_accepts_numpy_and_array_values():
    camera = build_message(CameraInfo, {"k": numpy.eye(3).flatten(), "d": array.array("d", [0.5])})
    assert camera.k.tolist()[0] == 1.0 and list(camera.d) == [0.5]
    assert build_message(BasicTypes, {"int16_value": numpy.int64(5)}).int16_value == 5


def test_build_message_accepts_ints_and_bytes_for_byte_fields():
    msg = build_message(BasicTypes, {"byte_value": 65})
    assert msg.byte_value == b"A"
    msg = build_message(UnboundedSequences, {"byte_values": [1, b"\x02"]})
    assert msg.byte_values == [b"\x01", b"\x02"]
    msg = build_message(UnboundedSequences, {"byte_values": b"ab"})
    assert msg.byte_values == [b"a", b"b"]
    msg = build_message(Arrays, {"byte_values": [0, 1, 2], "uint8_values": b"\x03\x04\x05"})
    assert msg.byte_values == [b"\x00", b"\x01", b"\x02"] and msg.uint8_values.tolist() == [3, 4, 5]


def test_build_message_fills_every_kind_of_array():
    values = {
        "bool_values": [True, False, True],
        "float32_values": [1, 2.5, -3],
        "int8_values": [-128, 0, 127],
        "uint64_values": [0, 1, 2 ** 64 - 1],
        "string_values": ["a", "b", "c"],
        "basic_types_values": [{"int32_value": 1}, {}, {"bool_value": True}],
    }
    msg = build_message(Arrays, values)
    assert msg.bool_values == [True, False, True]
    assert msg.float32_values.tolist() == [1.0, 2.5, -3.0]
    assert msg.uint64_values.tolist() == [0, 1, 2 ** 64 - 1]
    assert msg.basic_types_values[0].int32_value == 1
    assert msg.basic_types_values[2].bool_value is True


def test_build_message_fills_bounded_sequences_up_to_their_bound():
    msg = build_message(BoundedSequences, {"int32_values": [1, 2, 3], "string_values": ["x"]})
    assert list(msg.int32_values) == [1, 2, 3] and msg.string_values == ["x"]
    error = error_of(build_message, BoundedSequences, {"float64_values": [1, 2, 3, 4]})
    assert error.path == ("float64_values",)
    assert error.message == "float64[<=3] allows at most 3 items, got 4"


def test_build_message_takes_message_instances_as_they_are():
    pose = Pose()
    pose.position.x = 4.0
    assert build_message(PoseStamped, {"pose": pose}).pose.position.x == 4.0
    whole = PoseStamped()
    assert build_message(PoseStamped, whole) is whole


def test_build_message_builds_service_and_action_parts():
    assert build_message(Fibonacci.Goal, {"order": 5}).order == 5
    response = build_message(Trigger.Response, {"success": True, "message": "ok"})
    assert response.success is True and response.message == "ok"


@pytest.mark.parametrize(
    ("msg_type", "values", "path", "words"),
    [
        (PoseStamped, {"pose": {"position": {"x": "a"}}}, ("pose", "position", "x"), "expected float64"),
        (PoseStamped, {"pose": {"positon": {}}}, ("pose", "positon"), "did you mean 'position'"),
        (Path, {"poses": [{}, {"header": {"frame_id": 3}}]}, ("poses", 1, "header", "frame_id"), "expected string"),
        (CameraInfo, {"k": [1, 2]}, ("k",), "exactly 9 items"),
        (UInt8MultiArray, {"data": [1, 300]}, ("data", 1), "out of range for uint8"),
        (BasicTypes, {"int32_value": 0.5}, ("int32_value",), "expected int32"),
        (BasicTypes, {"bool_value": 0}, ("bool_value",), "expected boolean"),
        (Strings, {"bounded_string_value": "y" * 30}, ("bounded_string_value",), "at most 22 characters"),
        (PoseStamped, {"pose": 5}, ("pose",), "expected geometry_msgs/msg/Pose"),
    ],
)
def test_build_message_errors_name_the_path_and_the_expected_type(msg_type, values, path, words):
    error = error_of(build_message, msg_type, values)
    assert error.path == path
    assert words in error.message
    assert str(error).startswith(format_path(path) + ": ")


def test_build_message_rejects_an_unrendered_placeholder():
    error = error_of(build_message, Point, {"x": LATER})
    assert error.path == ("x",)
    assert "not known" in error.message


def test_build_message_results_pass_the_generated_setter_checks():
    msg = build_message(BasicTypes, {"float32_value": 1, "int8_value": -3, "byte_value": 1})
    assert msg._check_fields is True  # the generated setters checked every assignment


def _as_data(value):
    """A message as the plain dicts and lists a tree file would give."""
    if hasattr(type(value), "get_fields_and_field_types"):
        return {name: _as_data(getattr(value, name)) for name in type(value).get_fields_and_field_types()}
    if isinstance(value, numpy.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple, array.array)):
        return [_as_data(item) for item in value]
    if isinstance(value, bytes) and len(value) == 1:
        return value[0]
    return value


def test_build_message_round_trips_every_test_msgs_fixture():
    names = ["Arrays", "BasicTypes", "BoundedPlainSequences", "BoundedSequences", "Builtins", "Constants",
             "Defaults", "Empty", "MultiNested", "Nested", "Strings", "UnboundedSequences", "WStrings"]
    for name in names:
        for msg in message_fixtures.get_test_msg(name):
            data = _as_data(msg)
            rebuilt = build_message(type(msg), data)
            assert rebuilt == msg, name


def test_interface_error_is_a_value_error_and_keeps_message_and_path():
    error = InterfaceError("bad", ("poses", 2, "header"))
    assert isinstance(error, ValueError)
    assert error.message == "bad" and error.path == ("poses", 2, "header")
    assert str(error) == "poses[2].header: bad"
    assert str(InterfaceError("bad")) == "bad"
    assert format_path(()) == ""


def test_the_module_stays_quick():
    env = dict(os.environ)
    code = (
        "import time; t = time.perf_counter();"
        "import bt_ros.ros.interfaces as i; from nav_msgs.msg import Path;"
        "v = {'poses': [{'pose': {'position': {'x': n}}} for n in range(2000)]};"
        "i.check_values(Path, v); i.build_message(Path, v);"
        "print(time.perf_counter() - t)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env, timeout=60)
    assert float(result.stdout) < 3.0
