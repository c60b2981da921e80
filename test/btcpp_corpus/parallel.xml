<?xml version="1.0"?>
<!-- Parallel: success_count / failure_count, negative counts from the end, decided by the
     child that makes the outcome certain; the others are halted. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="both">
      <Parallel name="two_of_three" success_count="2" failure_count="2">
        <Q_RRS name="arm"/>
        <Q_RF name="base"/>
        <Q_RRRRS name="camera"/>
      </Parallel>
      <Parallel name="all" success_count="-1" failure_count="1">
        <Q_RS name="p"/>
        <Q_RRRF name="q"/>
      </Parallel>
      <Parallel name="defaults">
        <Q_S name="r"/>
        <Q_RS name="s"/>
      </Parallel>
    </Sequence>
  </BehaviorTree>
</root>
