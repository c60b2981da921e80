<?xml version="1.0"?>
<!-- Timeout, Delay and Sleep with deadlines no test reaches: they pass ticks through
     (expiry is wall time in BT.CPP and is not compared). The parallel never decides
     within the plan, so Sleep and Delay are never halted and restarted (BT.CPP 4.8
     races there: the cancelled timer's handler clears the next activation's flag). -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Parallel name="p" success_count="-1" failure_count="1">
      <Timeout name="bounded" msec="100000"><Q_RRS name="drive"/></Timeout>
      <Delay name="later" delay_msec="100000"><Q_S name="never_started"/></Delay>
      <Sleep name="nap" msec="100000"/>
      <ReactiveFallback name="until_done">
        <Q_FFFS name="done"/>
        <Timeout name="halted_from_above" msec="100000"><Q_R name="long"/></Timeout>
      </ReactiveFallback>
    </Parallel>
  </BehaviorTree>
</root>
