<nodes>
  <node id="C" x="0" y="0" type="traffic_light"/>
  <node id="W" x="-400" y="0"/>
  <node id="E" x="400" y="0"/>
  <node id="N" x="173.2" y="300"/>
  <node id="S" x="-173.2" y="-300"/>
</nodes>
