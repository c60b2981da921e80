<?xml version="1.0"?>
<!-- Sequence: resumes at the running child; a failure ends the activation; the next
     activation starts at the first child again. -->
<!-- plan: tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="seq">
      <Q_S name="first"/>
      <AlwaysSuccess name="ok"/>
      <Q_RRSF name="second"/>
      <Q_RS name="third"/>
    </Sequence>
  </BehaviorTree>
</root>
