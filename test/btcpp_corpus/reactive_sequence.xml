<?xml version="1.0"?>
<!-- ReactiveSequence: the condition in front is re-checked every tick; when it fails,
     the running action behind it is halted in the same tick. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <ReactiveSequence name="guarded">
      <Q_SSSFS name="battery_ok"/>
      <Q_S name="ready"/>
      <Q_RRRRRS name="move"/>
    </ReactiveSequence>
  </BehaviorTree>
</root>
