<!--
  vibeact: the held cylinder of peg_climb (the paper's Can Climb): radius 0.03 m, 0.22 m long, 0.15 kg — a
  drink-can-sized cylinder the LEAP hand can wrap (the YCB master chef can, r 0.051 m, is too wide for it).
  Body origin at the centre; z along the axis.
-->
<mujoco model="climb_can">
  <worldbody>
    <body name="climb_can">
      <geom name="climb_can" type="cylinder" size="0.03 0.11" mass="0.15" friction="1.0 0.005 0.0001"
        rgba="0.2 0.35 0.75 1"/>
    </body>
  </worldbody>
</mujoco>
