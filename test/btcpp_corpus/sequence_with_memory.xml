<?xml version="1.0"?>
<!-- SequenceWithMemory: after a failure the next activation resumes at the failed child;
     BT.CPP returns RUNNING after every child that succeeds on its first tick. -->
<!-- plan: tick tick tick tick tick halt tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SequenceWithMemory name="mission">
      <Q_S name="leg1"/>
      <Q_FRS name="leg2"/>
      <Q_RRS name="leg3"/>
      <Q_S name="leg4"/>
    </SequenceWithMemory>
  </BehaviorTree>
</root>
