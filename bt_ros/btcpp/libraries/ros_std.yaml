# bt_ros node library: BehaviorTree.CPP node IDs for standard ROS 2 interfaces.
# Always available to XML trees. The port names follow BehaviorTree.ROS2
# (service_name, action_name, topic_name), so <TriggerService service_name="dock"/>
# reads like a BT.ROS2 tree. See bt_ros/btcpp/library.py for the format.
nodes:
  TriggerService:
    description: Calls a std_srvs/Trigger service; SUCCESS when response.success.
    service: trigger
    type: std_srvs/srv/Trigger
    ports:
      service_name: {in: service, doc: the service to call}
      timeout: {in: timeout, default: "30", doc: seconds for the response}
      message: {out: response.message, doc: the response's message}
  SetBoolService:
    description: Calls a std_srvs/SetBool service with data; SUCCESS when response.success.
    service: set_bool
    type: std_srvs/srv/SetBool
    ports:
      service_name: {in: service, doc: the service to call}
      data: {in: request.data, type: bool, doc: the value sent}
      timeout: {in: timeout, default: "30", doc: seconds for the response}
      message: {out: response.message, doc: the response's message}
  PublishString:
    description: Publishes one std_msgs/String; SUCCESS.
    topic: chatter
    type: std_msgs/msg/String
    ports:
      topic_name: {in: topic, doc: the topic}
      data: {in: msg.data, doc: the text}
  PublishBool:
    description: Publishes one std_msgs/Bool; SUCCESS.
    topic: flag
    type: std_msgs/msg/Bool
    ports:
      topic_name: {in: topic, doc: the topic}
      data: {in: msg.data, type: bool, doc: the value}
  PublishFloat64:
    description: Publishes one std_msgs/Float64; SUCCESS.
    topic: value
    type: std_msgs/msg/Float64
    ports:
      topic_name: {in: topic, doc: the topic}
      data: {in: msg.data, type: double, doc: the value}
  PublishEmpty:
    description: Publishes one std_msgs/Empty; SUCCESS.
    topic: signal
    type: std_msgs/msg/Empty
    ports:
      topic_name: {in: topic, doc: the topic}
  FibonacciAction:
    description: Sends a test_msgs/Fibonacci goal; SUCCESS when it succeeds.
    ros_action: fibonacci
    type: test_msgs/action/Fibonacci
    ports:
      action_name: {in: ros_action, doc: the action server}
      order: {in: goal.order, type: int, doc: how many numbers}
      sequence: {out: result.sequence, doc: the numbers}
  IsBoolTopicTrue:
    description: SUCCESS while the latest std_msgs/Bool on the topic is true.
    kind: condition
    topic: flag
    type: std_msgs/msg/Bool
    expr: msg.data
    ports:
      topic_name: {in: topic, doc: the topic}
  WaitForBoolTopic:
    description: RUNNING until a std_msgs/Bool with the wanted value arrives; FAILURE after timeout.
    kind: wait_for
    topic: flag
    type: std_msgs/msg/Bool
    expr: "msg.data == {value}"
    ports:
      topic_name: {in: topic, doc: the topic}
      value: {default: "true", type: bool, doc: the value waited for}
      timeout: {in: timeout, default: "60", doc: seconds}
  IsBatteryAbove:
    description: SUCCESS while the latest sensor_msgs/BatteryState's percentage (0..1) is above min_level.
    kind: condition
    topic: battery
    type: sensor_msgs/msg/BatteryState
    expr: "msg.percentage > {min_level}"
    ports:
      topic_name: {in: topic, default: battery, doc: the topic}
      min_level: {default: "0.2", type: double, doc: the fraction}
  WaitForBatteryAbove:
    description: RUNNING until a sensor_msgs/BatteryState's percentage is above min_level; FAILURE after timeout.
    kind: wait_for
    topic: battery
    type: sensor_msgs/msg/BatteryState
    expr: "msg.percentage > {min_level}"
    ports:
      topic_name: {in: topic, default: battery, doc: the topic}
      min_level: {default: "0.95", type: double, doc: the fraction}
      timeout: {in: timeout, default: "600", doc: seconds}
