<!--
  vibeact: square peg, 0.03 x 0.03 x 0.10 m, 0.05 kg; fits peg_hole (0.034 m square hole, 2 mm
  clearance on each side). Body origin at the centre; z along the peg's length.
-->
<mujoco model="peg">
  <worldbody>
    <body name="peg">
      <geom name="peg" type="box" size="0.015 0.015 0.05" mass="0.05" friction="0.5 0.005 0.0001"
        rgba="0.3 0.7 0.35 1"/>
    </body>
  </worldbody>
</mujoco>
