<!--
  vibeact: cracker box, sized like the YCB object 003_cracker_box: 0.16 x 0.06 x 0.21 m, 0.411 kg.
  Body origin at the box centre; x along the 0.16 m side, z along the 0.21 m height.
-->
<mujoco model="cracker_box">
  <worldbody>
    <body name="cracker_box">
      <geom name="box" type="box" size="0.08 0.03 0.105" mass="0.411" friction="0.6 0.005 0.0001"
        rgba="0.85 0.2 0.15 1"/>
    </body>
  </worldbody>
</mujoco>
