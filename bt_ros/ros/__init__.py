"""ROS 2 glue for bt_ros: leaves that talk to ROS, and the executor node."""
