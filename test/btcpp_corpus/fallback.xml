<?xml version="1.0"?>
<!-- Fallback: tries children in order until one does not fail; resumes at a running one. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Fallback name="try">
      <Q_F name="already_there"/>
      <Q_RF name="plan_a"/>
      <Q_RRSF name="plan_b"/>
      <AlwaysFailure name="never"/>
    </Fallback>
  </BehaviorTree>
</root>
