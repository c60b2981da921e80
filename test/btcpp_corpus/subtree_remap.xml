<?xml version="1.0"?>
<!-- SubTree ports: {key} remapping both ways and a literal; the subtree's own keys stay
     in its blackboard. Needs the XML importer (bt_ros YAML subtrees have no ports). The
     subtree root has no name: see subtree_autoremap.xml for the naming bug. -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <Script name="init" code="start := 3; result := 0; label := 'none'"/>
      <SubTree ID="AddStep" name="add" input="{start}" tag="fast" output="{result}" named="{label}"/>
      <Q_RS name="between"/>
      <SubTree ID="AddStep" name="again" input="{result}" tag="slow" output="{result}" named="{label}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="AddStep">
    <Sequence>
      <Q_S name="work"/>
      <Script name="compute" code="local := input * 2; output := local + 1; named := tag"/>
    </Sequence>
  </BehaviorTree>
</root>
