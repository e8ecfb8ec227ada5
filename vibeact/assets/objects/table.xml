<!--
  vibeact: the work table. Body origin on the floor under the centre of the top; top surface at z = 0.75 m
  (vibeact.clone.scene.TABLE_TOP_Z). 0.6 m deep (x) by 0.9 m wide (y). The scene attaches it as a fixed
  body (no joint).
-->
<mujoco model="table">
  <worldbody>
    <body name="table">
      <geom name="top" type="box" size="0.3 0.45 0.02" pos="0 0 0.73" friction="0.6 0.005 0.0001"
        rgba="0.62 0.5 0.38 1"/>
      <geom name="leg_1" type="box" size="0.025 0.025 0.355" pos="0.26 0.41 0.355" rgba="0.4 0.4 0.4 1"/>
      <geom name="leg_2" type="box" size="0.025 0.025 0.355" pos="-0.26 0.41 0.355" rgba="0.4 0.4 0.4 1"/>
      <geom name="leg_3" type="box" size="0.025 0.025 0.355" pos="0.26 -0.41 0.355" rgba="0.4 0.4 0.4 1"/>
      <geom name="leg_4" type="box" size="0.025 0.025 0.355" pos="-0.26 -0.41 0.355" rgba="0.4 0.4 0.4 1"/>
    </body>
  </worldbody>
</mujoco>
