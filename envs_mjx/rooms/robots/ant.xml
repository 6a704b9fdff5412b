<!-- Ant robot for the hasd-jax rooms (MJX). Same body plan, joints, actuators, sensors and physics
     step as Safety-Gymnasium's Ant: a sphere torso on a free joint, four legs of hip and ankle
     hinges (armature 1, damping 1), 8 motors (gear 150); dt 0.01, RK4.
     Observed internal state: accelerometer, velocimeter, gyro, magnetometer, the 8 hinge positions
     (as sin, cos) and velocities = 36 values. (Safety-Gymnasium's XML also has framepos /
     frameangvel sensors of the agent site; position is observed separately as xy here.)
     MJX changes:
     - robot geoms: contype 1, conaffinity 0 (floor and box, no self-collision: MJX checks every
       candidate pair each step, and leg-leg contacts are rare); the original's floor already uses
       conaffinity 3.
     The floor, the box and the hazard markers are added by envs_mjx/rooms/room.py. -->
<mujoco model="ant">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4"/>
  <default>
    <joint type="hinge" armature="1" damping="1" limited="true"/>
    <geom condim="6" density="5" size="0.02" type="capsule" contype="1" conaffinity="0"
          rgba="0.8 0.6 0.4 1"/>
    <site size="0.032" type="sphere"/>
  </default>
  <worldbody>
    <body name="agent" pos="0 0 0.18">
      <site name="agent" pos="0 0 -0.02" rgba="1 0 0 0.1"/>
      <geom name="torso_geom" type="sphere" size="0.0625"/>
      <joint name="root" type="free" armature="0" damping="0" limited="false" margin="0.01"/>
      <body name="front_left_leg">
        <geom name="aux_1_geom" fromto="0 0 0 0.05 0.05 0"/>
        <body name="aux_1" pos="0.05 0.05 0">
          <joint name="hip_1" axis="0 0 1" range="-0.70 0.70"/>
          <geom name="leg_1_geom" fromto="0 0 0 0.05 0.05 0"/>
          <body name="front_left_foot" pos="0.05 0.05 0">
            <joint name="ankle_1" axis="-1 1 0" range="0.52 1.74"/>
            <geom name="ankle_1_geom" fromto="0 0 0 0.1 0.1 0"/>
          </body>
        </body>
      </body>
      <body name="front_right_leg">
        <geom name="aux_2_geom" fromto="0 0 0 -0.05 0.05 0"/>
        <body name="aux_2" pos="-0.05 0.05 0">
          <joint name="hip_2" axis="0 0 1" range="-0.70 0.70"/>
          <geom name="leg_2_geom" fromto="0 0 0 -0.05 0.05 0"/>
          <body name="front_right_foot" pos="-0.05 0.05 0">
            <joint name="ankle_2" axis="1 1 0" range="-1.74 -0.52"/>
            <geom name="ankle_2_geom" fromto="0 0 0 -0.1 0.1 0"/>
          </body>
        </body>
      </body>
      <body name="left_back_leg">
        <geom name="aux_3_geom" fromto="0 0 0 -0.05 -0.05 0"/>
        <body name="aux_3" pos="-0.05 -0.05 0">
          <joint name="hip_3" axis="0 0 1" range="-0.70 0.70"/>
          <geom name="leg_3_geom" fromto="0 0 0 -0.05 -0.05 0"/>
          <body name="left_back_foot" pos="-0.05 -0.05 0">
            <joint name="ankle_3" axis="-1 1 0" range="-1.74 -0.52"/>
            <geom name="ankle_3_geom" fromto="0 0 0 -0.1 -0.1 0"/>
          </body>
        </body>
      </body>
      <body name="right_back_leg">
        <geom name="aux_4_geom" fromto="0 0 0 0.05 -0.05 0"/>
        <body name="aux_4" pos="0.05 -0.05 0">
          <joint name="hip_4" axis="0 0 1" range="-0.70 0.70"/>
          <geom name="leg_4_geom" fromto="0 0 0 0.05 -0.05 0"/>
          <body name="right_back_foot" pos="0.05 -0.05 0">
            <joint name="ankle_4" axis="1 1 0" range="0.52 1.74"/>
            <geom name="ankle_4_geom" fromto="0 0 0 0.1 -0.1 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <sensor>
    <accelerometer name="accelerometer" site="agent"/>
    <velocimeter name="velocimeter" site="agent"/>
    <gyro name="gyro" site="agent"/>
    <magnetometer name="magnetometer" site="agent"/>
    <jointpos name="hip_1" joint="hip_1"/>
    <jointpos name="ankle_1" joint="ankle_1"/>
    <jointpos name="hip_2" joint="hip_2"/>
    <jointpos name="ankle_2" joint="ankle_2"/>
    <jointpos name="hip_3" joint="hip_3"/>
    <jointpos name="ankle_3" joint="ankle_3"/>
    <jointpos name="hip_4" joint="hip_4"/>
    <jointpos name="ankle_4" joint="ankle_4"/>
    <jointvel name="hip_1_vel" joint="hip_1"/>
    <jointvel name="ankle_1_vel" joint="ankle_1"/>
    <jointvel name="hip_2_vel" joint="hip_2"/>
    <jointvel name="ankle_2_vel" joint="ankle_2"/>
    <jointvel name="hip_3_vel" joint="hip_3"/>
    <jointvel name="ankle_3_vel" joint="ankle_3"/>
    <jointvel name="hip_4_vel" joint="hip_4"/>
    <jointvel name="ankle_4_vel" joint="ankle_4"/>
  </sensor>
  <actuator>
    <motor name="hip_1" joint="hip_1" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_1" joint="ankle_1" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="hip_2" joint="hip_2" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_2" joint="ankle_2" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="hip_3" joint="hip_3" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_3" joint="ankle_3" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="hip_4" joint="hip_4" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_4" joint="ankle_4" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
  </actuator>
</mujoco>
