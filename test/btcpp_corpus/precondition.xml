<?xml version="1.0"?>
<!-- Precondition (if/else): checked when the child starts, not while it runs. -->
<!-- plan: tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="s">
      <RunOnce name="once" then_skip="false"><Script name="init" code="k := 0"/></RunOnce>
      <Script name="count" code="k = k + 1"/>
      <Fallback name="f">
        <Precondition name="only_odd" if="k == 1 || k == 3 || k == 5" else="FAILURE">
          <Q_RSRRS name="odd_work"/>
        </Precondition>
        <Precondition name="else_running" if="k &gt; 100" else="RUNNING">
          <Q_S name="never"/>
        </Precondition>
      </Fallback>
    </Sequence>
  </BehaviorTree>
</root>
