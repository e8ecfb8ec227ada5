<!--
  vibeact: UFACTORY xArm7 arm (no gripper), primitive collision geometry.

  Kinematics (link offsets, joint axes and ranges), link inertials and the position-servo gains are taken
  as facts from MuJoCo Menagerie's ufactory_xarm7 model (BSD-3-Clause, Copyright (c) 2018 UFACTORY Inc.;
  see assets/README.md). The geometry is our own: capsules and cylinders sized roughly like the links, no
  meshes. Frames: link_base at the base's bottom face, z up; the arm points straight up at q = 0.
  `attachment_site` is the tool flange (z out of the flange).

  Collision bits (shared with leap_right.xml): 1 world and objects, 2 arm links and palm, 4 fingertips,
  8/16/32/64 index/middle/ring/thumb links. The arm collides with the world, the objects and the
  fingertips, never with itself or with the hand's other links.
-->
<mujoco model="vibeact_xarm7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="xarm7">
      <joint axis="0 0 1" range="-6.28319 6.28319" armature="0.1" frictionloss="1"/>
      <position inheritrange="1"/>
      <geom contype="2" conaffinity="1" density="0" rgba="0.92 0.92 0.92 1"/>
      <site size="0.005" rgba="1 0 0 1" group="4"/>
      <!-- the three motor sizes of the xArm7: shoulder (1, 2), elbow/forearm (3, 4, 5), wrist (6, 7) -->
      <default class="size1">
        <joint damping="10"/>
        <position kp="1500" kv="150" forcerange="-50 50"/>
      </default>
      <default class="size2">
        <joint damping="5"/>
        <position kp="1000" kv="100" forcerange="-30 30"/>
      </default>
      <default class="size3">
        <joint damping="2"/>
        <position kp="800" kv="80" forcerange="-20 20"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link_base" childclass="xarm7">
      <inertial pos="-0.0211 -0.0016 0.0565" quat="0.6968 0.2018 0.1039 0.6804" mass="0.886"
        diaginertia="0.00382 0.00335 0.00168"/>
      <geom name="link_base_col" type="cylinder" size="0.063 0.065" pos="0 0 0.065"/>
      <body name="link1" pos="0 0 0.267">
        <inertial pos="-0.0002 0.029 -0.0123" quat="0.979 -0.2028 -0.0044 -0.0227" mass="2.382"
          diaginertia="0.00569 0.00533 0.00294"/>
        <joint name="joint1" class="size1"/>
        <geom name="link1_col" type="capsule" size="0.05" fromto="0 0 -0.125 0 0 -0.03"/>
        <geom name="link1_j2_col" type="cylinder" size="0.05 0.06" quat="1 -1 0 0"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial pos="0.0002 -0.1286 0.0174" quat="0.502 0.8648 -0.0078 0.0048" mass="1.869"
            diaginertia="0.0096 0.00938 0.00201"/>
          <joint name="joint2" range="-2.059 2.0944" class="size1"/>
          <geom name="link2_col" type="capsule" size="0.046" fromto="0 -0.05 0 0 -0.2 0"/>
          <body name="link3" pos="0 -0.293 0" quat="1 1 0 0">
            <inertial pos="0.0466 -0.0246 -0.0077" quat="0.9138 0.2898 0.2815 -0.0416" mass="1.638"
              diaginertia="0.00352 0.00294 0.00196"/>
            <joint name="joint3" class="size2"/>
            <geom name="link3_col" type="capsule" size="0.045" fromto="0 0 -0.09 0 0 0"/>
            <geom name="link3_j4_col" type="cylinder" size="0.045 0.05" pos="0.0525 0 0" quat="1 -1 0 0"/>
            <body name="link4" pos="0.0525 0 0" quat="1 1 0 0">
              <inertial pos="0.0705 -0.1158 0.012" quat="0.4221 0.852 -0.126 0.2828" mass="1.727"
                diaginertia="0.00657 0.00648 0.00187"/>
              <joint name="joint4" range="-0.19198 3.927" class="size2"/>
              <geom name="link4_elbow_col" type="capsule" size="0.042" fromto="0 -0.03 0 0.0775 -0.06 0"/>
              <geom name="link4_col" type="capsule" size="0.042" fromto="0.0775 -0.06 0 0.0775 -0.25 0"/>
              <body name="link5" pos="0.0775 -0.3425 0" quat="1 1 0 0">
                <inertial pos="-0.0003 0.016 -0.026" quat="0.9993 -0.0304 0.0006 0.0212" mass="1.320"
                  diaginertia="0.00535 0.00499 0.00135"/>
                <joint name="joint5" class="size2"/>
                <geom name="link5_col" type="capsule" size="0.04" fromto="0 0 -0.09 0 0 -0.04"/>
                <geom name="link5_j6_col" type="cylinder" size="0.04 0.045" quat="1 -1 0 0"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial pos="0.0647 0.0328 0.0214" quat="-0.2177 0.7724 0.1626 0.5741" mass="1.325"
                    diaginertia="0.00245 0.00222 0.00107"/>
                  <joint name="joint6" range="-1.69297 3.14159" class="size3"/>
                  <geom name="link6_col" type="capsule" size="0.038" fromto="0.035 0 0 0.076 0 0"/>
                  <geom name="link6_j7_col" type="cylinder" size="0.038 0.03" pos="0.076 0.05 0" quat="1 -1 0 0"/>
                  <body name="link7" pos="0.076 0.097 0" quat="1 -1 0 0">
                    <inertial pos="0 -0.0068 -0.011" quat="0.4876 0.5121 -0.5121 0.4876" mass="0.17"
                      diaginertia="0.000132 0.000093 0.0000585"/>
                    <joint name="joint7" class="size3"/>
                    <geom name="flange_col" type="cylinder" size="0.036 0.008" pos="0 0 -0.008"
                      rgba="0.75 0.75 0.75 1"/>
                    <site name="attachment_site"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1" class="size1"/>
    <position name="joint2" joint="joint2" class="size1"/>
    <position name="joint3" joint="joint3" class="size2"/>
    <position name="joint4" joint="joint4" class="size2"/>
    <position name="joint5" joint="joint5" class="size2"/>
    <position name="joint6" joint="joint6" class="size3"/>
    <position name="joint7" joint="joint7" class="size3"/>
  </actuator>

  <keyframe>
    <!-- the home pose of the Menagerie model and mink's xArm + LEAP example -->
    <key name="home" qpos="0 -0.247 0 0.909 0 1.15644 0" ctrl="0 -0.247 0 0.909 0 1.15644 0"/>
  </keyframe>
</mujoco>
