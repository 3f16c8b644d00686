<edges>
  <edge id="W0W1" from="W0" to="W1" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="W1C" from="W1" to="C" numLanes="3" speed="13.89" width="3.5"/>
  <edge id="CW1" from="C" to="W1" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="W1W0" from="W1" to="W0" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="E0E1" from="E0" to="E1" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="E1C" from="E1" to="C" numLanes="3" speed="13.89" width="3.5"/>
  <edge id="CE1" from="C" to="E1" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="E1E0" from="E1" to="E0" numLanes="2" speed="13.89" width="3.5"/>
  <edge id="N2C" from="N" to="C" numLanes="1" speed="11.11" width="3.5"/>
  <edge id="C2N" from="C" to="N" numLanes="1" speed="11.11" width="3.5"/>
  <edge id="S2C" from="S" to="C" numLanes="1" speed="11.11" width="3.5"/>
  <edge id="C2S" from="C" to="S" numLanes="1" speed="11.11" width="3.5"/>
</edges>
