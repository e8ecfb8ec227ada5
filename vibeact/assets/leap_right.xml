<!--
  vibeact: right LEAP hand, primitive collision geometry.

  Kinematics (body offsets and orientations, joint axes and ranges) and link inertials are taken as facts
  from the LEAP hand descriptions (dexsuite/dex-urdf leap_hand_right.urdf and MuJoCo Menagerie's
  leap_hand/right_hand.xml, both MIT, Copyright 2023 Ananye Agarwal); actuator settings from mink's
  xArm + LEAP example model (Apache-2.0). See assets/README.md. The geometry is our own: a few boxes per
  link and one capsule per fingertip, no meshes.

  Frame of the root body `palm`: the palm frame of the LEAP descriptions (finger bases along -y,
  index at +y, thumb at -x). Joint names follow Menagerie / vibeact.schema.HAND_JOINTS:
  <finger>_mcp (flexion at the knuckle, LEAP motor 1/5/9), <finger>_rot (ab/adduction, motor 0/4/8),
  <finger>_pip, <finger>_dip; thumb th_cmc, th_axl, th_mcp, th_ipl (motors 12 to 15).

  Collision bits (shared with xarm7.xml): 1 world and objects, 2 palm and arm, 4 fingertips,
  8/16/32/64 index/middle/ring/thumb links. Links of one finger never collide with each other nor with
  the palm; different fingers' links do; every fingertip touches the world, the palm, the arm, the other
  fingers and the other fingertips (never its own finger's links).
-->
<mujoco model="vibeact_leap_right">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="leap">
      <joint axis="0 0 -1" armature="0.01" damping="0.01" frictionloss="0.001"/>
      <position kp="20" dampratio="1" inheritrange="1" forcerange="-0.95 0.95"/>
      <geom type="box" density="0" rgba="0.2 0.2 0.2 1"/>
      <site size="0.003" rgba="1 0.3 0.3 1" group="4"/>
      <default class="palm"><geom contype="2" conaffinity="1"/></default>
      <default class="index"><geom contype="8" conaffinity="113"/></default>
      <default class="middle"><geom contype="16" conaffinity="105"/></default>
      <default class="ring"><geom contype="32" conaffinity="89"/></default>
      <default class="thumb"><geom contype="64" conaffinity="57"/></default>
      <!-- fingertip pads: touch everything but their own finger's links -->
      <default class="tip">
        <geom type="capsule" size="0.011" condim="4" friction="1 0.005 0.0001" rgba="0.95 0.95 0.95 1"/>
        <default class="index_tip"><geom contype="4" conaffinity="119"/></default>
        <default class="middle_tip"><geom contype="4" conaffinity="111"/></default>
        <default class="ring_tip"><geom contype="4" conaffinity="95"/></default>
        <default class="thumb_tip"><geom contype="4" conaffinity="63"/></default>
      </default>
      <default class="mcp"><joint range="-0.314 2.23"/></default>
      <default class="rot"><joint range="-1.047 1.047"/></default>
      <default class="pip"><joint range="-0.506 1.885"/></default>
      <default class="dip"><joint range="-0.366 2.042"/></default>
      <default class="th_cmc"><joint range="-0.349 2.094"/></default>
      <default class="th_axl"><joint range="-0.47 2.443"/></default>
      <default class="th_mcp"><joint range="-1.2 1.9"/></default>
      <default class="th_ipl"><joint range="-1.34 1.88"/></default>
    </default>
  </default>

  <worldbody>
    <body name="palm" childclass="leap">
      <inertial pos="-0.0495 -0.0429 -0.0102" quat="0.5656 0.4276 -0.575 0.4083" mass="0.237"
        diaginertia="0.000407 0.000305 0.000181"/>
      <geom name="palm_col" class="palm" size="0.032 0.06 0.023" pos="-0.03 -0.035 -0.011"/>
      <geom name="palm_heel_col" class="palm" size="0.021 0.026 0.023" pos="-0.079 -0.053 -0.0115"/>
      <site name="palm_site" pos="-0.045 -0.035 -0.034"/>

      <!-- index -->
      <body name="if_bs" pos="-0.007 0.023 -0.0187" quat="0.5 0.5 0.5 -0.5">
        <inertial pos="-0.0225 0.0339 0.0164" quat="0.3881 0.678 -0.2477 0.5731" mass="0.044"
          diaginertia="1.75e-05 1.615e-05 7.21e-06"/>
        <joint name="if_mcp" class="mcp"/>
        <geom name="if_bs_col" class="index" size="0.008 0.011 0.017" pos="0 0.01 0.0147"/>
        <geom name="if_bs_motor_col" class="index" size="0.016 0.022 0.012" pos="-0.025 0.035 0.0147"/>
        <body name="if_px" pos="-0.0122 0.0381 0.0145" quat="0.5 -0.5 -0.5 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" quat="0 0.7071 0 0.7071" mass="0.032"
            diaginertia="4.885e-06 4.373e-06 3.093e-06"/>
          <joint name="if_rot" class="rot"/>
          <geom name="if_px_col" class="index" size="0.016 0.012 0.011" pos="0.0075 -0.0002 -0.011"/>
          <body name="if_md" pos="0.015 0.0143 -0.013" quat="0.5 0.5 -0.5 0.5">
            <inertial pos="0.0054 -0.0291 0.015" quat="0.6872 0.6872 0.1665 0.1665" mass="0.037"
              diaginertia="8.28e-06 8.16e-06 5.395e-06"/>
            <joint name="if_pip" class="pip"/>
            <geom name="if_md_col" class="index" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
            <geom name="if_md_motor_col" class="index" size="0.016 0.011 0.013" pos="0.0075 -0.034 0.015"/>
            <body name="if_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" quat="0.7029 0.7106 -0.0213 -0.0214" mass="0.016"
                diaginertia="3.719e-06 3.024e-06 1.652e-06"/>
              <joint name="if_dip" class="dip"/>
              <geom name="if_ds_col" class="index" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
              <geom name="index_tip" class="index_tip" fromto="0 -0.026 0.015 0 -0.037 0.015"/>
              <site name="index_tip_site" pos="0 -0.04 0.015"/>
            </body>
          </body>
        </body>
      </body>

      <!-- middle -->
      <body name="mf_bs" pos="-0.0071 -0.0224 -0.0187" quat="0.5 0.5 0.5 -0.5">
        <inertial pos="-0.0225 0.0339 0.0164" quat="0.3881 0.678 -0.2477 0.5731" mass="0.044"
          diaginertia="1.75e-05 1.615e-05 7.21e-06"/>
        <joint name="mf_mcp" class="mcp"/>
        <geom name="mf_bs_col" class="middle" size="0.008 0.011 0.017" pos="0 0.01 0.0147"/>
        <geom name="mf_bs_motor_col" class="middle" size="0.016 0.022 0.012" pos="-0.025 0.035 0.0147"/>
        <body name="mf_px" pos="-0.0122 0.0381 0.0145" quat="0.5 -0.5 -0.5 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" quat="0 0.7071 0 0.7071" mass="0.032"
            diaginertia="4.885e-06 4.373e-06 3.093e-06"/>
          <joint name="mf_rot" class="rot"/>
          <geom name="mf_px_col" class="middle" size="0.016 0.012 0.011" pos="0.0075 -0.0002 -0.011"/>
          <body name="mf_md" pos="0.015 0.0143 -0.013" quat="0.5 0.5 -0.5 0.5">
            <inertial pos="0.0054 -0.0291 0.015" quat="0.6872 0.6872 0.1665 0.1665" mass="0.037"
              diaginertia="8.28e-06 8.16e-06 5.395e-06"/>
            <joint name="mf_pip" class="pip"/>
            <geom name="mf_md_col" class="middle" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
            <geom name="mf_md_motor_col" class="middle" size="0.016 0.011 0.013" pos="0.0075 -0.034 0.015"/>
            <body name="mf_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" quat="0.7029 0.7106 -0.0213 -0.0214" mass="0.016"
                diaginertia="3.719e-06 3.024e-06 1.652e-06"/>
              <joint name="mf_dip" class="dip"/>
              <geom name="mf_ds_col" class="middle" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
              <geom name="middle_tip" class="middle_tip" fromto="0 -0.026 0.015 0 -0.037 0.015"/>
              <site name="middle_tip_site" pos="0 -0.04 0.015"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ring -->
      <body name="rf_bs" pos="-0.0071 -0.0678 -0.0187" quat="0.5 0.5 0.5 -0.5">
        <inertial pos="-0.0225 0.0339 0.0164" quat="0.3881 0.678 -0.2477 0.5731" mass="0.044"
          diaginertia="1.75e-05 1.615e-05 7.21e-06"/>
        <joint name="rf_mcp" class="mcp"/>
        <geom name="rf_bs_col" class="ring" size="0.008 0.011 0.017" pos="0 0.01 0.0147"/>
        <geom name="rf_bs_motor_col" class="ring" size="0.016 0.022 0.012" pos="-0.025 0.035 0.0147"/>
        <body name="rf_px" pos="-0.0122 0.0381 0.0145" quat="0.5 -0.5 -0.5 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" quat="0 0.7071 0 0.7071" mass="0.032"
            diaginertia="4.885e-06 4.373e-06 3.093e-06"/>
          <joint name="rf_rot" class="rot"/>
          <geom name="rf_px_col" class="ring" size="0.016 0.012 0.011" pos="0.0075 -0.0002 -0.011"/>
          <body name="rf_md" pos="0.015 0.0143 -0.013" quat="0.5 0.5 -0.5 0.5">
            <inertial pos="0.0054 -0.0291 0.015" quat="0.6872 0.6872 0.1665 0.1665" mass="0.037"
              diaginertia="8.28e-06 8.16e-06 5.395e-06"/>
            <joint name="rf_pip" class="pip"/>
            <geom name="rf_md_col" class="ring" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
            <geom name="rf_md_motor_col" class="ring" size="0.016 0.011 0.013" pos="0.0075 -0.034 0.015"/>
            <body name="rf_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" quat="0.7029 0.7106 -0.0213 -0.0214" mass="0.016"
                diaginertia="3.719e-06 3.024e-06 1.652e-06"/>
              <joint name="rf_dip" class="dip"/>
              <geom name="rf_ds_col" class="ring" size="0.009 0.011 0.016" pos="0 -0.011 0.015"/>
              <geom name="ring_tip" class="ring_tip" fromto="0 -0.026 0.015 0 -0.037 0.015"/>
              <site name="ring_tip_site" pos="0 -0.04 0.015"/>
            </body>
          </body>
        </body>
      </body>

      <!-- thumb -->
      <body name="th_mp" pos="-0.0693 -0.0012 -0.0216" quat="0.7071 0 0.7071 0">
        <inertial pos="-0.0075 -0.0002 -0.011" quat="0 0.7071 0 0.7071" mass="0.032"
          diaginertia="4.885e-06 4.373e-06 3.093e-06"/>
        <joint name="th_cmc" class="th_cmc"/>
        <geom name="th_mp_col" class="thumb" size="0.016 0.012 0.011" pos="-0.0075 -0.0002 -0.011"/>
        <body name="th_bs" pos="0 0.0143 -0.013" quat="0.5 0.5 -0.5 0.5">
          <inertial pos="0 0 -0.0071" quat="0.7071 0.7071 0 0" mass="0.003"
            diaginertia="6.19e-07 5.35e-07 2.15e-07"/>
          <joint name="th_axl" class="th_axl"/>
          <geom name="th_bs_col" class="thumb" size="0.008 0.016 0.01" pos="0 0 -0.011"/>
          <body name="th_px" pos="0 0.0145 -0.017" quat="0.7071 -0.7071 0 0">
            <inertial pos="-0.0021 0.0159 -0.0137" quat="0.6985 0.6974 -0.1049 0.1213" mass="0.038"
              diaginertia="9.87e-06 9.33e-06 4.36e-06"/>
            <joint name="th_mcp" class="th_mcp"/>
            <geom name="th_px_motor_col" class="thumb" size="0.012 0.02 0.012" pos="-0.002 0.0125 -0.014"/>
            <geom name="th_px_col" class="thumb" size="0.008 0.01 0.015" pos="0 0.04 -0.014"/>
            <body name="th_ds" pos="0 0.0466 0.0002" quat="0 0 0 1">
              <inertial pos="0.001 -0.0242 -0.0144" quat="0.3529 0.3113 -0.6328 0.6149" mass="0.049"
                diaginertia="2.086e-05 2.04e-05 4.71e-06"/>
              <joint name="th_ipl" class="th_ipl"/>
              <geom name="th_ds_col" class="thumb" size="0.012 0.019 0.012" pos="0.002 -0.012 -0.015"/>
              <geom name="thumb_tip" class="thumb_tip" fromto="0 -0.036 -0.015 0 -0.047 -0.015"/>
              <site name="thumb_tip_site" pos="0 -0.05 -0.015"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="if_mcp" joint="if_mcp" class="leap"/>
    <position name="if_rot" joint="if_rot" class="leap"/>
    <position name="if_pip" joint="if_pip" class="leap"/>
    <position name="if_dip" joint="if_dip" class="leap"/>
    <position name="mf_mcp" joint="mf_mcp" class="leap"/>
    <position name="mf_rot" joint="mf_rot" class="leap"/>
    <position name="mf_pip" joint="mf_pip" class="leap"/>
    <position name="mf_dip" joint="mf_dip" class="leap"/>
    <position name="rf_mcp" joint="rf_mcp" class="leap"/>
    <position name="rf_rot" joint="rf_rot" class="leap"/>
    <position name="rf_pip" joint="rf_pip" class="leap"/>
    <position name="rf_dip" joint="rf_dip" class="leap"/>
    <position name="th_cmc" joint="th_cmc" class="leap"/>
    <position name="th_axl" joint="th_axl" class="leap"/>
    <position name="th_mcp" joint="th_mcp" class="leap"/>
    <position name="th_ipl" joint="th_ipl" class="leap"/>
  </actuator>
</mujoco>
