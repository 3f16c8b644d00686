<connections>
  <!-- The bays: lane 2 turns left only; lanes 0 and 1 go straight (and right from 0). -->
  <connection from="W0W1" to="W1C" fromLane="0" toLane="0"/>
  <connection from="W0W1" to="W1C" fromLane="1" toLane="1"/>
  <connection from="W0W1" to="W1C" fromLane="1" toLane="2"/>
  <connection from="W1C" to="C2N" fromLane="2" toLane="0"/>
  <connection from="W1C" to="CE1" fromLane="1" toLane="1"/>
  <connection from="W1C" to="CE1" fromLane="0" toLane="0"/>
  <connection from="W1C" to="C2S" fromLane="0" toLane="0"/>
  <connection from="E0E1" to="E1C" fromLane="0" toLane="0"/>
  <connection from="E0E1" to="E1C" fromLane="1" toLane="1"/>
  <connection from="E0E1" to="E1C" fromLane="1" toLane="2"/>
  <connection from="E1C" to="C2S" fromLane="2" toLane="0"/>
  <connection from="E1C" to="CW1" fromLane="1" toLane="1"/>
  <connection from="E1C" to="CW1" fromLane="0" toLane="0"/>
  <connection from="E1C" to="C2N" fromLane="0" toLane="0"/>
</connections>
