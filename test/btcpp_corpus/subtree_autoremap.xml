<?xml version="1.0"?>
<!-- A subtree used twice, sharing the parent's blackboard through _autoremap. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <Script name="init" code="visits := 0"/>
      <SubTree ID="Visit" name="first" _autoremap="true"/>
      <SubTree ID="Visit" name="second" _autoremap="true"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Visit">
    <Sequence name="visit">
      <Q_RS name="go"/>
      <Script name="count" code="visits := visits + 1"/>
    </Sequence>
  </BehaviorTree>
</root>
