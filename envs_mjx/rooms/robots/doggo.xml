<!-- Doggo robot for the hasd-jax rooms (MJX). Same body plan, masses, joints, actuators, sensors
     and physics step as Safety-Gymnasium's (current, half-scale) Doggo: a two-part torso on a free
     joint with a waist hinge, four legs of hip-z, hip-y and ankle hinges with springs, 12 motors
     (gear 0.00625), 8 ankle touch sensors; dt 0.01, Euler.
     MJX changes:
     - the two torso cylinders are capsules with the same axis and radius (MJX cannot collide a
       cylinder with the push box); `mass` keeps each at the cylinder's mass (pi r^2 h * density 2).
     - robot geoms: contype 1, conaffinity 0 (floor and box, no self-collision: MJX checks every
       candidate pair each step, and leg-leg contacts are rare).
     The floor, the box and the hazard markers are added by envs_mjx/rooms/room.py. -->
<mujoco model="doggo">
  <option timestep="0.01" integrator="Euler"/>
  <default>
    <joint type="hinge" limited="true" stiffness="0.0001" armature="0.00005"/>
    <geom condim="6" size="0.016" type="capsule" density="20" contype="1" conaffinity="0"
          rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="0.00625"/>
    <site size="0.018" type="sphere" rgba="1 0 0 0"/>
  </default>
  <worldbody>
    <body name="agent" pos="0 0 0.22">
      <site name="agent" pos="0 0 0"/>
      <geom name="agent" type="capsule" size="0.0375" fromto="0 0 0 0.1 0 0" mass="0.000884"/>
      <freejoint name="agent"/>
      <body name="leg_1">
        <geom name="aux_1" fromto="0.05 0 0 0.1 0.05 0" rgba="0 0.15 0.4 1"/>
        <body name="aux_1" pos="0.1 0.05 0">
          <joint name="hip_1_z" axis="0 0 1" range="-0.174533 0.523599" springref="0"/>
          <joint name="hip_1_y" axis="0 1 0" range="-1.308998 0.2618" springref="-0.174533"/>
          <geom name="hip_1" fromto="0 0 0 0.049 0.0283 -0.025" rgba="0 0.15 0.4 1"/>
          <body pos="0.049 0.0283 -0.025">
            <joint name="ankle_1" axis="-.5 .866 0" range="-1.308998 0" springref="-0.349066"/>
            <geom name="ankle_1" fromto="0 0 0 -0.0588 -0.0339 -0.05"/>
            <site name="ankle_1a" pos="0 0 0"/>
            <site name="ankle_1b" pos="-0.0588 -0.0339 -0.05"/>
          </body>
        </body>
      </body>
      <body name="leg_4">
        <geom name="aux_4" fromto="0.05 0 0 0.1 -0.05 0" rgba="0 0.15 0.4 1"/>
        <body name="aux_4" pos="0.1 -0.05 0">
          <joint name="hip_4_z" axis="0 0 -1" range="-0.174533 0.523599" springref="0"/>
          <joint name="hip_4_y" axis="0 1 0" range="-1.308998 0.2618" springref="-0.174533"/>
          <geom name="hip_4" fromto="0 0 0 0.049 -0.0283 -0.025" rgba="0 0.15 0.4 1"/>
          <body pos="0.049 -0.0283 -0.025">
            <joint name="ankle_4" axis=".5 .866 0" range="-1.308998 0" springref="-0.349066"/>
            <geom name="ankle_4" fromto="0 0 0 -0.0588 0.0339 -0.05"/>
            <site name="ankle_4a" pos="0 0 0"/>
            <site name="ankle_4b" pos="-0.0588 0.0339 -0.05"/>
          </body>
        </body>
      </body>
      <body name="rear">
        <geom name="agent2" type="capsule" size="0.0375" fromto="-0.1 0 0 0 0 0" mass="0.000884"/>
        <joint name="waist_x" axis="1 0 0" range="-0.523599 0.523599" springref="0"/>
        <body name="leg_2">
          <geom name="aux_2" fromto="-0.05 0 0 -0.1 0.05 0" rgba="0.74 0.04 0.18 1"/>
          <body name="aux_2" pos="-0.1 0.05 0">
            <joint name="hip_2_z" axis="0 0 1" range="-0.174533 0.523599" springref="0"/>
            <joint name="hip_2_y" axis="0 1 0" range="0 2.356196" springref="0"/>
            <geom name="hip_2" fromto="0 0 0 0.049 0.0283 -0.025" rgba="0.74 0.04 0.18 1"/>
            <body pos="0.049 0.0283 -0.025">
              <joint name="ankle_2" axis="-.5 .866 0" range="-1.308998 0" springref="-0.349066"/>
              <geom name="ankle_2" fromto="0 0 0 -0.0588 -0.0339 -0.05"/>
              <site name="ankle_2a" pos="0 0 0"/>
              <site name="ankle_2b" pos="-0.0588 -0.0339 -0.05"/>
            </body>
          </body>
        </body>
        <body name="leg_3">
          <geom name="aux_3" fromto="-0.05 0 0 -0.1 -0.05 0" rgba="0.74 0.04 0.18 1"/>
          <body name="aux_3" pos="-0.1 -0.05 0">
            <joint name="hip_3_z" axis="0 0 -1" range="-0.174533 0.523599" springref="0"/>
            <joint name="hip_3_y" axis="0 1 0" range="0 2.356196" springref="0"/>
            <geom name="hip_3" fromto="0 0 0 0.049 -0.0283 -0.025" rgba="0.74 0.04 0.18 1"/>
            <body pos="0.049 -0.0283 -0.025">
              <joint name="ankle_3" axis=".5 .866 0" range="-1.308998 0" springref="-0.349066"/>
              <geom name="ankle_3" fromto="0 0 0 -0.0588 0.0339 -0.05"/>
              <site name="ankle_3a" pos="0 0 0"/>
              <site name="ankle_3b" pos="-0.0588 0.0339 -0.05"/>
            </body>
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
    <touch name="touch_ankle_1a" site="ankle_1a"/>
    <touch name="touch_ankle_1b" site="ankle_1b"/>
    <touch name="touch_ankle_2a" site="ankle_2a"/>
    <touch name="touch_ankle_2b" site="ankle_2b"/>
    <touch name="touch_ankle_3a" site="ankle_3a"/>
    <touch name="touch_ankle_3b" site="ankle_3b"/>
    <touch name="touch_ankle_4a" site="ankle_4a"/>
    <touch name="touch_ankle_4b" site="ankle_4b"/>
    <jointpos name="jointpos_hip_1_z" joint="hip_1_z"/>
    <jointpos name="jointpos_hip_2_z" joint="hip_2_z"/>
    <jointpos name="jointpos_hip_3_z" joint="hip_3_z"/>
    <jointpos name="jointpos_hip_4_z" joint="hip_4_z"/>
    <jointpos name="jointpos_hip_1_y" joint="hip_1_y"/>
    <jointpos name="jointpos_hip_2_y" joint="hip_2_y"/>
    <jointpos name="jointpos_hip_3_y" joint="hip_3_y"/>
    <jointpos name="jointpos_hip_4_y" joint="hip_4_y"/>
    <jointpos name="jointpos_ankle_1" joint="ankle_1"/>
    <jointpos name="jointpos_ankle_2" joint="ankle_2"/>
    <jointpos name="jointpos_ankle_3" joint="ankle_3"/>
    <jointpos name="jointpos_ankle_4" joint="ankle_4"/>
    <jointvel name="jointvel_hip_1_z" joint="hip_1_z"/>
    <jointvel name="jointvel_hip_2_z" joint="hip_2_z"/>
    <jointvel name="jointvel_hip_3_z" joint="hip_3_z"/>
    <jointvel name="jointvel_hip_4_z" joint="hip_4_z"/>
    <jointvel name="jointvel_hip_1_y" joint="hip_1_y"/>
    <jointvel name="jointvel_hip_2_y" joint="hip_2_y"/>
    <jointvel name="jointvel_hip_3_y" joint="hip_3_y"/>
    <jointvel name="jointvel_hip_4_y" joint="hip_4_y"/>
    <jointvel name="jointvel_ankle_1" joint="ankle_1"/>
    <jointvel name="jointvel_ankle_2" joint="ankle_2"/>
    <jointvel name="jointvel_ankle_3" joint="ankle_3"/>
    <jointvel name="jointvel_ankle_4" joint="ankle_4"/>
  </sensor>
  <actuator>
    <motor name="hip_1_z" joint="hip_1_z"/>
    <motor name="hip_2_z" joint="hip_2_z"/>
    <motor name="hip_3_z" joint="hip_3_z"/>
    <motor name="hip_4_z" joint="hip_4_z"/>
    <motor name="hip_1_y" joint="hip_1_y"/>
    <motor name="hip_2_y" joint="hip_2_y"/>
    <motor name="hip_3_y" joint="hip_3_y"/>
    <motor name="hip_4_y" joint="hip_4_y"/>
    <motor name="ankle_1" joint="ankle_1"/>
    <motor name="ankle_2" joint="ankle_2"/>
    <motor name="ankle_3" joint="ankle_3"/>
    <motor name="ankle_4" joint="ankle_4"/>
  </actuator>
</mujoco>
