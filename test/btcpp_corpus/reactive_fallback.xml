<?xml version="1.0"?>
<!-- ReactiveFallback: a higher-priority child that succeeds (or runs) halts the lower
     running one in the same tick. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <ReactiveFallback name="priorities">
      <Q_FFFSF name="goal_reached"/>
      <Q_FFFFFR name="emergency"/>
      <Q_RRRRRRS name="work"/>
    </ReactiveFallback>
  </BehaviorTree>
</root>
