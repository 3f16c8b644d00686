<!-- A signalized crossroads whose opposing stream comes on a 70 km/h road and drives on
     into a 30 km/h street beyond the junction (tests/test_fall.py). -->
<nodes>
  <node id="C" x="0" y="0" type="traffic_light"/>
  <node id="W" x="-400" y="0"/>
  <node id="E" x="400" y="0"/>
  <node id="N" x="0" y="300"/>
  <node id="S" x="0" y="-300"/>
</nodes>
