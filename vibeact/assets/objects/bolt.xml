<!--
  vibeact: bolt fixture for the nut: a round base plate (radius 0.05 m, 0.01 m thick) with a smooth
  vertical shaft (radius 0.011 m, 0.08 m above the plate), 0.4 kg. No thread. Body origin at the centre of
  the bottom face (set it on the table at z = TABLE_TOP_Z).
-->
<mujoco model="bolt">
  <worldbody>
    <body name="bolt">
      <geom name="plate" type="cylinder" size="0.05 0.005" pos="0 0 0.005" mass="0.35" rgba="0.4 0.4 0.45 1"/>
      <geom name="shaft" type="cylinder" size="0.011 0.04" pos="0 0 0.05" mass="0.05" rgba="0.75 0.75 0.78 1"/>
    </body>
  </worldbody>
</mujoco>
