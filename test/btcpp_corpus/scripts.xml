<?xml version="1.0"?>
<!-- Script and ScriptCondition: counters, ordered statements, a loop that ends on a
     condition over the blackboard. -->
<!-- plan: tick tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <Script name="init" code="picked := 0; tries := 0; total := 2 * 3"/>
      <RetryUntilSuccessful name="until_done" num_attempts="-1">
        <Sequence name="one">
          <Script name="count" code="tries := tries + 1; picked = picked + 2"/>
          <Q_RS name="pick"/>
          <ScriptCondition name="enough" code="picked >= total &amp;&amp; !(tries &lt; 3)"/>
        </Sequence>
      </RetryUntilSuccessful>
      <ScriptCondition name="check" code="picked == 6 || tries != 3"/>
    </Sequence>
  </BehaviorTree>
</root>
