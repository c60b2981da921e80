<?xml version="1.0"?>
<!-- Pre- and post-conditions on any node: _skipIf, _failureIf, _successIf, _while,
     _onSuccess, _onFailure, _post. Needs the XML importer and bt_ros's condition kinds. -->
<!-- plan: tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <Script name="init" code="armed := 1; ok := 0; bad := 0; posts := 0"/>
      <Q_S name="skipped" _skipIf="armed == 1"/>
      <Q_F name="short_cut" _successIf="armed == 1"/>
      <Fallback name="f">
        <Q_S name="refused" _failureIf="ok == 0"/>
        <Q_RS name="worker" _onSuccess="ok := 1" _onFailure="bad := 1" _post="posts := posts + 1"/>
      </Fallback>
      <Q_RRRRRS name="guarded" _while="ok == 1"/>
    </Sequence>
  </BehaviorTree>
</root>
