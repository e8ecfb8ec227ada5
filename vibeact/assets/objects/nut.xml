<!--
  vibeact: hex nut for the bolt fixture: 0.05 m across flats, 0.02 m thick, a hexagonal hole 0.024 m
  across flats (fits the bolt's 0.022 m shaft), 0.03 kg. Six boxes, one per side of the hexagon: each
  spans radially from the hole (0.012 m) to the flat (0.025 m) and tangentially one side length
  (0.05 / sqrt(3) m), so the outer corners land on the hexagon's circumradius. No thread.
  Body origin at the centre; z along the nut's axis. Orientations are quaternions (no angle-unit ambiguity:
  MJCF reads euler angles in degrees unless the compiler says otherwise).
-->
<mujoco model="nut">
  <default>
    <geom type="box" size="0.0065 0.014434 0.01" mass="0.005" friction="0.5 0.005 0.0001" rgba="0.7 0.7 0.72 1"/>
  </default>
  <worldbody>
    <body name="nut">
      <geom name="side_0" pos="0.0185 0 0" quat="1 0 0 0"/>
      <geom name="side_1" pos="0.00925 0.016021 0" quat="0.866025 0 0 0.500000"/>
      <geom name="side_2" pos="-0.00925 0.016021 0" quat="0.500000 0 0 0.866025"/>
      <geom name="side_3" pos="-0.0185 0 0" quat="0 0 0 1"/>
      <geom name="side_4" pos="-0.00925 -0.016021 0" quat="-0.500000 0 0 0.866025"/>
      <geom name="side_5" pos="0.00925 -0.016021 0" quat="-0.866025 0 0 0.500000"/>
    </body>
  </worldbody>
</mujoco>
