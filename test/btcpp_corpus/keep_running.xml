<?xml version="1.0"?>
<!-- KeepRunningUntilFailure: RUNNING after every success, FAILURE on the first failure;
     no loop inside one tick. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Fallback name="f">
      <KeepRunningUntilFailure name="monitor">
        <Q_SRSSF name="check"/>
      </KeepRunningUntilFailure>
      <Q_RS name="recover"/>
    </Fallback>
  </BehaviorTree>
</root>
