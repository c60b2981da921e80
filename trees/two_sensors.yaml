# Start-up check with redundant sensors: the robot may go as soon as two of its
# three sensors (lidar, camera, sonar) report OK on their std_msgs/Bool topics.
# The parallel succeeds at the second report and halts the wait for the third;
# it fails as soon as two waits have timed out, since two successes are then
# impossible, without waiting for the third. Each sensor has its own boot
# deadline (short, so the example's tests run fast): the lidar spins up slowest.
# Ends SUCCESS after publishing "sensors ready" on /ready, or FAILURE (nothing published).
root:
  sequence:
    name: startup
    children:
      - parallel:
          name: sensors
          success_threshold: 2      # failure_threshold defaults to 3 - 2 + 1 = 2
          children:
            - wait_for: {name: lidar, topic: lidar_ok, type: std_msgs/msg/Bool, expr: "msg.data", timeout: 2}
            - wait_for: {name: camera, topic: camera_ok, type: std_msgs/msg/Bool, expr: "msg.data", timeout: 1}
            - wait_for: {name: sonar, topic: sonar_ok, type: std_msgs/msg/Bool, expr: "msg.data", timeout: 1}
      - action: {name: announce_ready, topic: ready, type: std_msgs/msg/String, msg: {data: "sensors ready"}}
