<?xml version="1.0"?>
<!-- IfThenElse: the condition (a ConditionNode, as in BT.CPP trees) picks the branch;
     with two children a false condition is a FAILURE. -->
<!-- plan: tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="both">
      <ForceSuccess name="fs">
        <IfThenElse name="two">
          <C_FSFS name="door_open"/>
          <Q_RS name="go_through"/>
        </IfThenElse>
      </ForceSuccess>
      <IfThenElse name="three">
        <C_SFFS name="charged"/>
        <Q_RRS name="work"/>
        <Q_RS name="charge"/>
      </IfThenElse>
    </Sequence>
  </BehaviorTree>
</root>
