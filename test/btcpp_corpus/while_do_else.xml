<?xml version="1.0"?>
<!-- WhileDoElse: the condition is re-checked every tick; when it changes, the branch that
     was running is halted and the other one ticked. -->
<!-- plan: tick tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="s">
      <WhileDoElse name="loop">
        <C_SSSFFSSF name="battery_ok"/>
        <Q_RRRRRRS name="work"/>
        <Q_RRS name="recharge"/>
      </WhileDoElse>
      <WhileDoElse name="two">
        <C_SF name="go"/>
        <Q_RS name="act"/>
      </WhileDoElse>
    </Sequence>
  </BehaviorTree>
</root>
