<!--
  Universal Robots UR5e (6-DoF arm) with a plain 12 cm tool, written for icf_jax.

  Kinematics: UR's published Denavit-Hartenberg parameters for the UR5e (standard DH),
    a = [0, -0.425, -0.3922, 0, 0, 0], d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996],
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0],
  source: Universal Robots, "DH parameters for calculations of kinematics and dynamics" (support
  article). Body i + 1 sits at Tz(d_i) Tx(a_i) Rx(alpha_i) in body i, whose hinge i turns about
  its own z axis, so the zero configuration is DH's (the arm stretched out along -x).
  Joint limits: +-2 pi, the elbow +-pi; velocity limits 180 deg/s (pi rad/s) for every joint
  (UR5e technical specifications).

  Link shapes: capsules of the datasheet's outer diameters (about 15 cm at the base and
  shoulder, 12 cm for the upper arm, 10 cm for the forearm, 9 cm for the wrists), along the DH
  links and the joint housings; the upper arm and forearm run 0.138 m and 0.007 m along the
  joint axes (UR's shoulder and elbow offsets). They are the collision geometry: the robot's
  collision spheres are generated from them when the model is loaded (icf_jax.robot.spheres,
  RobotSource.cover), not written here.

  Control points follow the icf_jax convention: sites named "cp_*" are body control points,
  the site named "ee" is the end effector (tool tip; its frame is the goal frame).
-->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 0"/>
  <custom>
    <numeric name="icf_velocity_limits" data="3.1416 3.1416 3.1416 3.1416 3.1416 3.1416"/>
  </custom>
  <default>
    <joint type="hinge" axis="0 0 1" limited="true" range="-6.2832 6.2832"/>
    <default class="link">
      <geom type="capsule" contype="1" conaffinity="1" density="1000" rgba="0.7 0.75 0.8 1"/>
    </default>
    <site size="0.01" rgba="1 0.3 0.1 1"/>
  </default>
  <worldbody>
    <body name="base">
      <geom class="link" type="cylinder" pos="0 0 0.03" size="0.075 0.03"/>
      <body name="shoulder_link">
        <joint name="shoulder_pan"/>
        <geom class="link" fromto="0 0 0.06 0 0 0.16" size="0.075"/>
        <body name="upper_arm_link" pos="0 0 0.1625" quat="0.70710678118654752 0.70710678118654752 0 0">
          <joint name="shoulder_lift"/>
          <geom class="link" fromto="0 0 -0.06 0 0 0.138" size="0.075"/>
          <geom class="link" fromto="0 0 0.138 -0.425 0 0.138" size="0.06"/>
          <site name="cp_upper_arm" pos="-0.21 0 0.138"/>
          <body name="forearm_link" pos="-0.425 0 0">
            <joint name="elbow" range="-3.1416 3.1416"/>
            <geom class="link" fromto="0 0 0.007 0 0 0.138" size="0.06"/>
            <geom class="link" fromto="0 0 0.007 -0.3922 0 0.007" size="0.05"/>
            <site name="cp_elbow" pos="0 0 0.07"/>
            <site name="cp_forearm" pos="-0.2 0 0.007"/>
            <body name="wrist_1_link" pos="-0.3922 0 0">
              <joint name="wrist_1"/>
              <geom class="link" fromto="0 0 0.007 0 0 0.1333" size="0.045"/>
              <site name="cp_wrist_1" pos="0 0 0.07"/>
              <body name="wrist_2_link" pos="0 0 0.1333" quat="0.70710678118654752 0.70710678118654752 0 0">
                <joint name="wrist_2"/>
                <geom class="link" fromto="0 0 -0.045 0 0 0.0997" size="0.045"/>
                <site name="cp_wrist_2" pos="0 0 0.05"/>
                <body name="wrist_3_link" pos="0 0 0.0997" quat="0.70710678118654752 -0.70710678118654752 0 0">
                  <joint name="wrist_3"/>
                  <geom class="link" fromto="0 0 -0.04 0 0 0.0996" size="0.045"/>
                  <geom class="link" type="cylinder" fromto="0 0 0.0996 0 0 0.2196" size="0.035" rgba="0.3 0.3 0.32 1"/>
                  <site name="cp_tool" pos="0 0 0.16"/>
                  <site name="ee" pos="0 0 0.2196"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
