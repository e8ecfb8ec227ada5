<!--
  vibeact: fixed surface rig: a base plate (0.14 x 0.36 x 0.01 m) carrying three surfaces side by side
  along y, each 0.12 x 0.10 m, of sliding friction 0.3 (y = -0.11), 0.6 (y = 0) and 1.0 (y = +0.11).
  The surfaces have priority="1", so a contact with one of them uses the surface's friction, whatever the
  fingertip's (MuJoCo otherwise takes the larger of the two). Body origin at the centre of the bottom face
  (set it on the table at z = TABLE_TOP_Z); the surfaces' tops are at z = 0.015. 2 kg.
-->
<mujoco model="surface_rig">
  <default>
    <geom type="box" size="0.06 0.05 0.0025" priority="1" condim="3" mass="0.1"/>
  </default>
  <worldbody>
    <body name="surface_rig">
      <geom name="plate" size="0.07 0.18 0.005" pos="0 0 0.005" priority="0" mass="1.7" rgba="0.3 0.3 0.3 1"/>
      <geom name="low_friction" pos="0 -0.11 0.0125" friction="0.3 0.005 0.0001" rgba="0.55 0.8 0.95 1"/>
      <geom name="mid_friction" pos="0 0 0.0125" friction="0.6 0.005 0.0001" rgba="0.6 0.85 0.55 1"/>
      <geom name="high_friction" pos="0 0.11 0.0125" friction="1.0 0.005 0.0001" rgba="0.95 0.6 0.45 1"/>
    </body>
  </worldbody>
</mujoco>
