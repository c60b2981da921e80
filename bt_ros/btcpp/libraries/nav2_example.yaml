# EXAMPLE ONLY: Nav2's BehaviorTree.CPP node IDs written as a bt_ros node library.
# nav2_msgs is not on PyPI, so bt_ros's tests check this file's shape only; on a ROS 2
# install with nav2_msgs, pass it with --library / node_libraries to run Nav2-style
# XML trees on bt_ros. Goals come from the blackboard (${key}); results go back to it.
nodes:
  NavigateToPose:
    ros_action: navigate_to_pose
    type: nav2_msgs/action/NavigateToPose
    timeout: 600
    ports:
      server_name: {in: ros_action, default: navigate_to_pose, doc: the action server}
      goal: {in: goal.pose, type: geometry_msgs::msg::PoseStamped, doc: destination}
      behavior_tree: {in: goal.behavior_tree, default: "", doc: Nav2 BT to use}
      error_code_id: {out: result.error_code, type: uint16, doc: Nav2's error code}
  ComputePathToPose:
    ros_action: compute_path_to_pose
    type: nav2_msgs/action/ComputePathToPose
    ports:
      server_name: {in: ros_action, default: compute_path_to_pose, doc: the action server}
      goal: {in: goal.goal, type: geometry_msgs::msg::PoseStamped, doc: destination}
      start: {in: goal.start, optional: true, type: geometry_msgs::msg::PoseStamped, doc: start (with use_start)}
      use_start: {in: goal.use_start, default: "false", type: bool}
      planner_id: {in: goal.planner_id, default: "", doc: the planner plugin}
      path: {out: result.path, type: nav_msgs::msg::Path, doc: the path found}
      error_code_id: {out: result.error_code, type: uint16}
  FollowPath:
    ros_action: follow_path
    type: nav2_msgs/action/FollowPath
    ports:
      server_name: {in: ros_action, default: follow_path}
      path: {in: goal.path, type: nav_msgs::msg::Path, doc: the path to follow}
      controller_id: {in: goal.controller_id, default: FollowPath}
      goal_checker_id: {in: goal.goal_checker_id, default: goal_checker}
      error_code_id: {out: result.error_code, type: uint16}
  Spin:
    ros_action: spin
    type: nav2_msgs/action/Spin
    ports:
      server_name: {in: ros_action, default: spin}
      spin_dist: {in: goal.target_yaw, default: "1.57", type: double}
      time_allowance: {in: goal.time_allowance.sec, default: "10", type: int}
  BackUp:
    ros_action: backup
    type: nav2_msgs/action/BackUp
    ports:
      server_name: {in: ros_action, default: backup}
      backup_dist: {in: goal.target.x, default: "0.15", type: double}
      backup_speed: {in: goal.speed, default: "0.025", type: double}
  Wait:
    ros_action: wait
    type: nav2_msgs/action/Wait
    ports:
      server_name: {in: ros_action, default: wait}
      wait_duration: {in: goal.time.sec, default: "1", type: int}
  ClearEntireCostmap:
    service: local_costmap/clear_entirely_local_costmap
    type: nav2_msgs/srv/ClearEntireCostmap
    success: "true"
    ports:
      service_name: {in: service, default: local_costmap/clear_entirely_local_costmap}
  IsBatteryLow:
    kind: condition
    topic: battery_status
    type: sensor_msgs/msg/BatteryState
    expr: "msg.percentage <= {min_battery}"
    ports:
      battery_topic: {in: topic, default: battery_status}
      min_battery: {default: "0.2", type: double}
