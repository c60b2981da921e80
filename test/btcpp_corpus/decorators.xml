<?xml version="1.0"?>
<!-- Inverter, ForceSuccess, ForceFailure, RunOnce (then_skip="false": the first result again). -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="chain">
      <Inverter name="not_blocked"><Q_RF name="blocked"/></Inverter>
      <ForceSuccess name="best_effort"><Q_RFS name="beep"/></ForceSuccess>
      <RunOnce name="calibrate_once" then_skip="false"><Q_RS name="calibrate"/></RunOnce>
      <Fallback name="either">
        <ForceFailure name="probe"><Q_S name="look"/></ForceFailure>
        <Q_RSF name="act"/>
      </Fallback>
    </Sequence>
  </BehaviorTree>
</root>
