<?xml version="1.0"?>
<!-- Deep nesting of every control and decorator. -->
<!-- plan: tick tick tick tick tick tick halt tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <ReactiveSequence name="top">
      <Inverter name="no_estop"><Q_FFFFFFFFFFS name="estop"/></Inverter>
      <Fallback name="tasks">
        <SequenceWithMemory name="mission">
          <RetryUntilSuccessful name="retry_nav" num_attempts="2">
            <ReactiveFallback name="nav">
              <Q_FFS name="at_goal"/>
              <Q_RF name="drive"/>
            </ReactiveFallback>
          </RetryUntilSuccessful>
          <Parallel name="work" success_count="1" failure_count="2">
            <Repeat name="scan" num_cycles="2"><Q_RS name="sweep"/></Repeat>
            <ForceSuccess name="fs"><Q_RRF name="lift"/></ForceSuccess>
          </Parallel>
        </SequenceWithMemory>
        <KeepRunningUntilFailure name="idle"><Q_S name="wait_here"/></KeepRunningUntilFailure>
      </Fallback>
    </ReactiveSequence>
  </BehaviorTree>
</root>
