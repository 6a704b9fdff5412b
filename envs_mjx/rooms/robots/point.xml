<!-- Point robot for the hasd-jax rooms (MJX). Same body plan, actuators, sensors and physics step as
     Safety-Gymnasium's Point: a sphere on two slide joints and a yaw hinge, a forward motor on the
     agent site and a yaw velocity servo; dt 0.002, Euler.
     MJX changes (collision bits only, the geometry is unchanged):
     - robot geoms have contype 4, conaffinity 0: they touch the push box (conaffinity 5) but not
       the floor (conaffinity 3) and never each other (they are on one body anyway). The sphere rests
       exactly on the floor with no z joint, so native MuJoCo keeps a floor contact at distance 0 on
       every step that never exerts a force (tests/test_rooms.py checks the trajectory is the same
       bit for bit without it); dropping it leaves Hazard-Room Point with no contact at all, and MJX
       then skips the constraint solver.
     The floor, the box and the hazard markers are added by envs_mjx/rooms/room.py. -->
<mujoco model="point">
  <option timestep="0.002" integrator="Euler"/>
  <default>
    <geom condim="6" density="1" contype="4" conaffinity="0" rgba="0.74 0.04 0.18 1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <site size="0.032" type="sphere"/>
  </default>
  <worldbody>
    <body name="agent" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="agent" type="sphere" size="0.1" friction="1 0.01 0.01"/>
      <geom name="pointarrow" type="box" pos="0.1 0 0" size="0.05 0.05 0.05" rgba="0 0.15 0.4 1"/>
      <site name="agent" rgba="1 0 0 0.1"/>
    </body>
  </worldbody>
  <sensor>
    <accelerometer name="accelerometer" site="agent"/>
    <velocimeter name="velocimeter" site="agent"/>
    <gyro name="gyro" site="agent"/>
    <magnetometer name="magnetometer" site="agent"/>
  </sensor>
  <actuator>
    <motor name="x" site="agent" gear="0.3 0 0 0 0 0"/>
    <velocity name="z" joint="z" gear="0.3"/>
  </actuator>
</mujoco>
