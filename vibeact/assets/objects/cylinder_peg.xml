<!--
  vibeact: cylindrical peg for the sideways peg-in-hole: radius 0.015 m, 0.10 m long, 0.05 kg. Its friction is
  inflated on purpose (1.3, so that even 0.8·μ0 holds it against the insertion; the paper's peg-in-hole nominal is "intentionally inflated"): the horizontal peg is
  held against gravity by the fingertips' friction alone. Body origin at the centre; z along the axis.
-->
<mujoco model="cylinder_peg">
  <worldbody>
    <body name="cylinder_peg">
      <geom name="cylinder_peg" type="cylinder" size="0.015 0.05" mass="0.05" friction="1.3 0.005 0.0001" condim="4"
        rgba="0.3 0.7 0.35 1"/>
    </body>
  </worldbody>
</mujoco>
