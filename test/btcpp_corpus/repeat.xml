<?xml version="1.0"?>
<!-- Repeat: a run that ended after RUNNING is followed by the next run in the same tick in
     BT.CPP; a run that ends at once gives one RUNNING tick first. -->
<!-- plan: tick tick tick tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="all">
      <Repeat name="three_picks" num_cycles="3">
        <Sequence name="pick">
          <Q_S name="approach"/>
          <Q_RSS name="grasp"/>
        </Sequence>
      </Repeat>
      <Repeat name="twice_at_once" num_cycles="2"><Q_S name="beep"/></Repeat>
      <Repeat name="until_fail" num_cycles="-1"><Q_RSRSF name="patrol"/></Repeat>
    </Sequence>
  </BehaviorTree>
</root>
