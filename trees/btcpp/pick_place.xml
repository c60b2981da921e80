<?xml version="1.0" encoding="UTF-8"?>
<!--
  Pick and place, written as a BehaviorTree.CPP v4 tree (the style of its tutorials) for
  the simulated robot (bt_ros_sim). The custom nodes are the bundled ros_std library's
  (TriggerService, IsBatteryAbove: BehaviorTree.ROS2-style ports such as service_name).
  Grasp is a SubTree with its own blackboard: its "tries" and "grasp_message" ports are
  remapped to the parent's grasp_tries and last_grasp. Ends SUCCESS at home with the
  object released (grasp_tries = 1); FAILURE after three grasp attempts when every
  approach stops short of the pre-grasp pose (bt_ros_sim pregrasp_miss_every:=1).
  Run it: bt_executor with -p tree_file:=trees/btcpp/pick_place.xml (see the README).
-->
<root BTCPP_format="4" main_tree_to_execute="PickAndPlace">

  <BehaviorTree ID="PickAndPlace">
    <Sequence name="pick_and_place">
      <Script name="reset" code="grasp_tries := 0; last_grasp := ''"/>
      <IsBatteryAbove name="battery_ok" min_level="0.2"/>
      <RetryUntilSuccessful name="grasp_retry" num_attempts="3">
        <SubTree ID="Grasp" tries="{grasp_tries}" grasp_message="{last_grasp}"/>
      </RetryUntilSuccessful>
      <Timeout name="go_home" msec="20000">
        <TriggerService name="move_home" service_name="move_home" message="{home_message}"/>
      </Timeout>
      <TriggerService name="release" service_name="gripper/open"/>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="Grasp">
    <Sequence name="grasp">
      <Script name="count" code="tries := tries + 1"/>
      <TriggerService name="approach" service_name="move_to_object" timeout="20"/>
      <Fallback name="ensure_pregrasp">
        <TriggerService name="in_pregrasp" service_name="check_pregrasp"/>
        <Sequence name="correct">
          <Sleep msec="100"/>
          <TriggerService name="approach_again" service_name="move_to_object" timeout="20"/>
          <TriggerService name="recheck" service_name="check_pregrasp"/>
        </Sequence>
      </Fallback>
      <TriggerService name="close" service_name="gripper/close" timeout="10" message="{grasp_message}"/>
    </Sequence>
  </BehaviorTree>

  <TreeNodesModel>
    <Action ID="TriggerService">
      <input_port name="service_name" type="std::string">the service to call</input_port>
      <input_port name="timeout" type="double" default="30">seconds for the response</input_port>
      <output_port name="message" type="std::string">the response's message</output_port>
    </Action>
    <Condition ID="IsBatteryAbove">
      <input_port name="topic_name" type="std::string" default="battery"/>
      <input_port name="min_level" type="double" default="0.2"/>
    </Condition>
    <SubTree ID="Grasp">
      <inout_port name="tries" type="int"/>
      <output_port name="grasp_message" type="std::string"/>
    </SubTree>
  </TreeNodesModel>
</root>
