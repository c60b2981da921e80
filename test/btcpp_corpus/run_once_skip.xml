<?xml version="1.0"?>
<!-- RunOnce with BT.CPP's default then_skip="true": SKIPPED after the first run, which its
     parent does not count. Needs the XML importer (the YAML path here has no SKIPPED run_once). -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="s">
      <RunOnce name="init_once"><Q_RS name="calibrate"/></RunOnce>
      <RunOnce name="fail_once"><Q_F name="probe"/></RunOnce>
      <Q_RS name="work"/>
    </Sequence>
  </BehaviorTree>
</root>
