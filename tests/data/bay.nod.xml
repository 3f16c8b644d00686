<nodes>
  <!-- A left-turn bay on split approaches: each arterial is two edges joined at a
       priority node (W1, E1), and the last 90 m widen to a lane of the left turn's own. -->
  <node id="C" x="0" y="0" type="traffic_light"/>
  <node id="W0" x="-520" y="0"/>
  <node id="W1" x="-90" y="0" type="priority"/>
  <node id="E0" x="520" y="0"/>
  <node id="E1" x="90" y="0" type="priority"/>
  <node id="N" x="0" y="250"/>
  <node id="S" x="0" y="-250"/>
</nodes>
