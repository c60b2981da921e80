<?xml version="1.0"?>
<!-- Halting the whole tree reaches every running leaf once, deepest first; the next tick
     starts fresh activations (SequenceWithMemory keeps its place). -->
<!-- plan: tick tick halt tick tick halt tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Parallel name="all" success_count="-1" failure_count="1">
      <Sequence name="s">
        <Q_S name="a"/>
        <Q_RRRRS name="b"/>
      </Sequence>
      <SequenceWithMemory name="m">
        <Q_RS name="c"/>
        <Q_RRRRRS name="d"/>
      </SequenceWithMemory>
      <Inverter name="i"><Q_RRRRRRRF name="e"/></Inverter>
      <Repeat name="r" num_cycles="-1"><Q_RS name="f"/></Repeat>
    </Parallel>
  </BehaviorTree>
</root>
