<!-- vibeact: 5 cm cube (wood-like, 0.1 kg). Body origin at the centre. -->
<mujoco model="cube">
  <worldbody>
    <body name="cube">
      <geom name="cube" type="box" size="0.025 0.025 0.025" mass="0.1" friction="0.6 0.005 0.0001"
        rgba="0.9 0.75 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
