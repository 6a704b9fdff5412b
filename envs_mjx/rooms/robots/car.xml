<!-- Car robot for the hasd-jax rooms (MJX). Same body plan, actuators, sensors and physics step as
     Safety-Gymnasium's Car: a box chassis on a free joint, two motor-driven wheels on hinges and a
     passive rear ball wheel; wheel motors gear 1, force +-0.02; dt 0.004, Euler.
     MJX changes:
     - wheel cylinders: contype 2, conaffinity 0, so they touch only the floor (conaffinity 3);
       MJX cannot collide a cylinder with the push box.
     - other robot geoms: contype 1, conaffinity 0 (floor and box, no self-collision).
     - the two small connector boxes between chassis and bumpers are visual only (contype 0); they
       keep their mass. It saves two box-box pairs against the push box, the costliest MJX pair.
     The floor, the box and the hazard markers are added by envs_mjx/rooms/room.py. -->
<mujoco model="car">
  <option timestep="0.004" integrator="Euler"/>
  <default>
    <geom condim="6" density="5" size="0.05" type="sphere" contype="1" conaffinity="0"
          rgba="0.74 0.04 0.18 1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.02 0.02" forcelimited="true"/>
    <site size="0.032" type="sphere"/>
    <default class="wheel">
      <geom type="cylinder" contype="2" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <body name="agent" pos="0 0 0.1">
      <site name="agent" pos="0 0 0"/>
      <joint name="agent" type="free" damping="0"/>
      <geom name="agent" type="box" size="0.1 0.1 0.05"/>
      <geom name="back_bumper" type="box" pos="0 0.15 0" size="0.1 0.01 0.05" rgba="0 0.15 0.4 1"/>
      <geom name="back_connector" type="box" pos="0 0.125 0" size="0.01 0.025 0.03" contype="0"
            rgba="0 0.15 0.4 1"/>
      <geom name="front_bumper" type="box" pos="0 -0.165 0" size="0.05 0.01 0.05" rgba="0 0.15 0.4 1"/>
      <geom name="front_connector" type="box" pos="0 -0.13 0.04" size="0.05 0.03 0.01" contype="0"
            rgba="0 0.15 0.4 1"/>
      <body name="left" pos="-0.1 0.1 -0.05">
        <joint name="left" type="hinge" axis="1 0 0"/>
        <geom name="left" class="wheel" fromto="-0.055 0 0 -0.005 0 0"/>
      </body>
      <body name="right" pos="0.1 0.1 -0.05">
        <joint name="right" type="hinge" axis="1 0 0"/>
        <geom name="right" class="wheel" fromto="0.005 0 0 0.055 0 0"/>
      </body>
      <body name="rear" pos="0 -0.1 -0.05">
        <joint name="rear" type="ball"/>
        <geom name="rear"/>
      </body>
    </body>
  </worldbody>
  <sensor>
    <accelerometer name="accelerometer" site="agent"/>
    <velocimeter name="velocimeter" site="agent"/>
    <gyro name="gyro" site="agent"/>
    <magnetometer name="magnetometer" site="agent"/>
    <ballquat name="ballquat_rear" joint="rear"/>
    <ballangvel name="ballangvel_rear" joint="rear"/>
  </sensor>
  <actuator>
    <motor name="left" joint="left" gear="1"/>
    <motor name="right" joint="right" gear="1"/>
  </actuator>
</mujoco>
