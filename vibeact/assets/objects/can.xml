<!--
  vibeact: food can, sized like the YCB object 002_master_chef_can: radius 0.051 m, height 0.14 m,
  0.414 kg. Body origin at the centre; z along the can's axis.
-->
<mujoco model="can">
  <worldbody>
    <body name="can">
      <geom name="can" type="cylinder" size="0.051 0.07" mass="0.414" friction="0.5 0.005 0.0001"
        rgba="0.2 0.35 0.75 1"/>
    </body>
  </worldbody>
</mujoco>
