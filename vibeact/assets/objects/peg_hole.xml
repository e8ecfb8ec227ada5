<!--
  vibeact: hole fixture for the peg, built of boxes: a 0.12 x 0.12 m block with a blind square hole,
  0.034 m wide and 0.04 m deep, 0.6 kg. Body origin at the centre of the bottom face (set it on the
  table at z = TABLE_TOP_Z); the hole opens upwards (+z), its floor at z = 0.01.
-->
<mujoco model="peg_hole">
  <worldbody>
    <body name="peg_hole">
      <geom name="floor" type="box" size="0.06 0.06 0.005" pos="0 0 0.005" mass="0.1" rgba="0.45 0.45 0.5 1"/>
      <geom name="wall_px" type="box" size="0.0215 0.06 0.02" pos="0.0385 0 0.03" mass="0.125"
        rgba="0.5 0.5 0.55 1"/>
      <geom name="wall_nx" type="box" size="0.0215 0.06 0.02" pos="-0.0385 0 0.03" mass="0.125"
        rgba="0.5 0.5 0.55 1"/>
      <geom name="wall_py" type="box" size="0.017 0.0215 0.02" pos="0 0.0385 0.03" mass="0.125"
        rgba="0.5 0.5 0.55 1"/>
      <geom name="wall_ny" type="box" size="0.017 0.0215 0.02" pos="0 -0.0385 0.03" mass="0.125"
        rgba="0.5 0.5 0.55 1"/>
    </body>
  </worldbody>
</mujoco>
