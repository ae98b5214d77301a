<!--
  Franka Emika Panda (7-DoF arm, fixed open hand), written for icf_jax.

  Kinematics: Franka's published modified-DH parameters (Craig convention),
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088], d = [0.333, 0, 0.316, 0, 0.384, 0, 0],
    alpha = [0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2], flange d = 0.107,
  source: Franka Control Interface documentation, "Robot and interface specifications".
  Joint position limits [rad] and velocity limits [rad/s] from the same page.
  The hand is mounted at the flange rotated by -pi/4 about z; the tool centre point (site "ee")
  is 0.1034 m from the flange along z (Franka Hand documentation).

  Collision spheres: figures taken from the published 59-sphere decomposition of the Panda
  (robowflex_resources via VAMP, Apache-2.0; ../shared/data/panda_mbm/panda_spherized.urdf),
  which uses the same link frames. The fingers are fixed fully open (0.04 m each).

  Control points follow the icf_jax convention: sites named "cp_*" are body control points,
  the site named "ee" is the end effector (its frame is the goal frame).
  Joint velocity limits are carried as the custom numeric "icf_velocity_limits".
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 0"/>
  <custom>
    <numeric name="icf_velocity_limits" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/>
  </custom>
  <default>
    <joint type="hinge" axis="0 0 1" limited="true"/>
    <default class="sphere">
      <geom type="sphere" contype="1" conaffinity="1" density="1000" rgba="0.9 0.9 0.92 0.6"/>
    </default>
    <site size="0.01" rgba="1 0.3 0.1 1"/>
  </default>
  <worldbody>
    <body name="link0">
      <geom class="sphere" pos="0 0 0.05" size="0.08"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom class="sphere" pos="0 -0.08 0" size="0.06"/>
        <geom class="sphere" pos="0 -0.03 0" size="0.06"/>
        <geom class="sphere" pos="0 0 -0.12" size="0.06"/>
        <geom class="sphere" pos="0 0 -0.17" size="0.06"/>
        <body name="link2" quat="0.70710678118654752 -0.70710678118654752 0 0">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom class="sphere" pos="0 0 0.03" size="0.06"/>
          <geom class="sphere" pos="0 0 0.08" size="0.06"/>
          <geom class="sphere" pos="0 -0.12 0" size="0.06"/>
          <geom class="sphere" pos="0 -0.17 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678118654752 0.70710678118654752 0 0">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom class="sphere" pos="0 0 -0.1" size="0.06"/>
            <geom class="sphere" pos="0 0 -0.06" size="0.05"/>
            <geom class="sphere" pos="0.08 0.06 0" size="0.055"/>
            <geom class="sphere" pos="0.08 0.02 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678118654752 0.70710678118654752 0 0">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom class="sphere" pos="-0.08 0.095 0" size="0.06"/>
              <geom class="sphere" pos="0 0 0.02" size="0.055"/>
              <geom class="sphere" pos="0 0 0.06" size="0.055"/>
              <geom class="sphere" pos="-0.08 0.06 0" size="0.055"/>
              <site name="cp_elbow" pos="0 0 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678118654752 -0.70710678118654752 0 0">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom class="sphere" pos="0 0.055 0" size="0.06"/>
                <geom class="sphere" pos="0 0.075 0" size="0.06"/>
                <geom class="sphere" pos="0 0 -0.22" size="0.06"/>
                <geom class="sphere" pos="0 0.05 -0.18" size="0.05"/>
                <geom class="sphere" pos="0.01 0.08 -0.14" size="0.025"/>
                <geom class="sphere" pos="0.01 0.085 -0.11" size="0.025"/>
                <geom class="sphere" pos="0.01 0.09 -0.08" size="0.025"/>
                <geom class="sphere" pos="0.01 0.095 -0.05" size="0.025"/>
                <geom class="sphere" pos="-0.01 0.08 -0.14" size="0.025"/>
                <geom class="sphere" pos="-0.01 0.085 -0.11" size="0.025"/>
                <geom class="sphere" pos="-0.01 0.09 -0.08" size="0.025"/>
                <geom class="sphere" pos="-0.01 0.095 -0.05" size="0.025"/>
                <site name="cp_forearm" pos="0 0.07 -0.12"/>
                <site name="cp_link5" pos="0 0.065 0"/>
                <body name="link6" quat="0.70710678118654752 0.70710678118654752 0 0">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom class="sphere" pos="0 0 0" size="0.05"/>
                  <geom class="sphere" pos="0.08 -0.01 0" size="0.05"/>
                  <geom class="sphere" pos="0.08 0.035 0" size="0.052"/>
                  <site name="cp_wrist" pos="0.08 0.01 0"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678118654752 0.70710678118654752 0 0">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom class="sphere" pos="0 0 0.07" size="0.05"/>
                    <geom class="sphere" pos="0.02 0.04 0.08" size="0.025"/>
                    <geom class="sphere" pos="0.04 0.02 0.08" size="0.025"/>
                    <geom class="sphere" pos="0.04 0.06 0.085" size="0.02"/>
                    <geom class="sphere" pos="0.06 0.04 0.085" size="0.02"/>
                    <body name="hand" pos="0 0 0.107" quat="0.92387953251128674 0 0 -0.38268343236508977">
                      <geom class="sphere" pos="0 -0.075 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 -0.045 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 -0.015 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 0.015 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 0.045 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 0.075 0.01" size="0.028"/>
                      <geom class="sphere" pos="0 -0.075 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 -0.045 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 -0.015 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 0.015 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 0.045 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 0.075 0.03" size="0.026"/>
                      <geom class="sphere" pos="0 -0.075 0.05" size="0.024"/>
                      <geom class="sphere" pos="0 -0.045 0.05" size="0.024"/>
                      <geom class="sphere" pos="0 -0.015 0.05" size="0.024"/>
                      <geom class="sphere" pos="0 0.015 0.05" size="0.024"/>
                      <geom class="sphere" pos="0 0.045 0.05" size="0.024"/>
                      <geom class="sphere" pos="0 0.075 0.05" size="0.024"/>
                      <site name="cp_hand" pos="0 0 0.03"/>
                      <site name="ee" pos="0 0 0.1034"/>
                      <body name="left_finger" pos="0 0.04 0.0584">
                        <geom class="sphere" pos="0 0.015 0.022" size="0.012"/>
                        <geom class="sphere" pos="0 0.008 0.044" size="0.012"/>
                        <site name="cp_lfinger" pos="0 0.012 0.033"/>
                      </body>
                      <body name="right_finger" pos="0 -0.04 0.0584">
                        <geom class="sphere" pos="0 -0.015 0.022" size="0.012"/>
                        <geom class="sphere" pos="0 -0.008 0.044" size="0.012"/>
                        <site name="cp_rfinger" pos="0 -0.012 0.033"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <!-- Franka's "ready" pose -->
    <key name="home" qpos="0 -0.785398163 0 -2.35619449 0 1.57079633 0.785398163"/>
  </keyframe>
</mujoco>
