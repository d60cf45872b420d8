<!--
  Free-floating planar space manipulator of the DME paper (shared/paper), section 4.

  Single source of truth for the robot. Python reads every physical
  parameter below from the compiled model (envs/dynamics.py); none is
  repeated in code.

  Bodies (all uniform rods, centre of mass at mid-length, inertia m*l^2/12):
    base  : link 0, 2000 kg, Izz 2040 kg m^2, length l0 = 3.5 m
    link1 : 50 kg, Izz 26 kg m^2, length 2.5 m
    link2 : 50 kg, Izz 26 kg m^2, length 2.5 m
    link3 : 50 kg, Izz 26 kg m^2, length 2.5 m
  payload: a point mass at the hand (body "payload", at the hand site's
           position on link3, no joint), 0 kg here; the env sets its mass per
           episode (EnvSettings.payload_mass) and MuJoCo carries it.
  Mount offset: joint 1 sits at the base's tip, l0/2 = 1.75 m from the
  base's centre of mass along the base x axis (body "link1" pos). Change it
  there, and only there.

  Degrees of freedom (qpos = qvel order): base_x, base_y, base_yaw, q1, q2, q3.
  q = 0 stretches the arm along the base x axis; angles are positive
  counter-clockwise about +z. No gravity, contacts, damping, friction,
  armature, springs or limits, so linear and angular momentum are conserved.

  Time step: 5 ms, one RK4 step per computed-torque tick (the env holds the
  torque over a tick). A 1 ms step gives the same episode torques to 4e-9
  relative (python -m studies.timestep_check).
-->
<mujoco model="space_manipulator">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.005" gravity="0 0 0" integrator="RK4">
    <flag contact="disable" gravity="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <joint damping="0" armature="0" frictionloss="0" stiffness="0" limited="false"/>
    <geom contype="0" conaffinity="0" density="0"/>
    <motor ctrllimited="false" forcelimited="false" gear="1"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.10 0.12 0.16" rgb2="0.14 0.16 0.20" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="4.5 -0.5 17" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="backdrop" type="plane" size="40 40 0.1" pos="0 0 -1" material="grid"/>

    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1"/>
      <!-- Ixx small but positive; only Izz enters planar motion. -->
      <inertial pos="0 0 0" mass="2000" diaginertia="1 2040 2040"/>
      <geom name="base_geom" type="box" size="1.75 0.9 0.3" rgba="0.75 0.75 0.8 1"/>
      <site name="base_com" pos="0 0 0.35" size="0.12" rgba="1 1 0 1"/>

      <body name="link1" pos="1.75 0 0">
        <joint name="q1" type="hinge" axis="0 0 1"/>
        <inertial pos="1.25 0 0" mass="50" diaginertia="0.1 26 26"/>
        <geom name="link1_geom" type="capsule" fromto="0 0 0 2.5 0 0" size="0.12" rgba="0.2 0.5 0.9 1"/>

        <body name="link2" pos="2.5 0 0">
          <joint name="q2" type="hinge" axis="0 0 1"/>
          <inertial pos="1.25 0 0" mass="50" diaginertia="0.1 26 26"/>
          <geom name="link2_geom" type="capsule" fromto="0 0 0 2.5 0 0" size="0.11" rgba="0.2 0.7 0.5 1"/>

          <body name="link3" pos="2.5 0 0">
            <joint name="q3" type="hinge" axis="0 0 1"/>
            <inertial pos="1.25 0 0" mass="50" diaginertia="0.1 26 26"/>
            <geom name="link3_geom" type="capsule" fromto="0 0 0 2.5 0 0" size="0.10" rgba="0.9 0.5 0.2 1"/>
            <site name="hand" pos="2.5 0 0" size="0.15" rgba="1 0.2 0.2 1"/>
            <!-- A captured object: a point mass welded at the hand, empty here (the robot
                 unloaded). The env writes its mass at reset (setting payload_mass). -->
            <body name="payload" pos="2.5 0 0">
              <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="tau1" joint="q1"/>
    <motor name="tau2" joint="q2"/>
    <motor name="tau3" joint="q3"/>
  </actuator>
</mujoco>
