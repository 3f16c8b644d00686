<!-- A signalized crossroads whose opposing road is a 30 km/h street up to a priority
     node 60 m before the junction and a 50 km/h road from there (tests/test_rise.py). -->
<nodes>
  <node id="C" x="0" y="0" type="traffic_light"/>
  <node id="W" x="-400" y="0"/>
  <node id="M" x="60" y="0" type="priority"/>
  <node id="E" x="460" y="0"/>
  <node id="N" x="0" y="300"/>
  <node id="S" x="0" y="-300"/>
</nodes>
