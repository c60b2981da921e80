<?xml version="1.0"?>
<!-- Switch2/Switch3: the variable's value (a string on BT.CPP's blackboard) picks the child;
     a change while a case runs halts it. -->
<!-- plan: tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <ReactiveSequence name="rs">
      <RunOnce name="once" then_skip="false"><Script name="init" code="step := 0; mode := 'dock'"/></RunOnce>
      <Script name="count" code="step = step + 1" _onSuccess="seen := step"/>
      <Script name="change" code="mode = 'explore'" _skipIf="step &lt; 3"/>
      <Switch3 name="by_mode" variable="{mode}" case_1="dock" case_2="explore" case_3="idle">
        <Q_RRRS name="docking"/>
        <Q_RRRRS name="exploring"/>
        <Q_S name="idling"/>
        <Q_F name="unknown"/>
      </Switch3>
    </ReactiveSequence>
  </BehaviorTree>
</root>
