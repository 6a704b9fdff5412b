<!-- Racecar robot for the hasd-jax rooms (MJX). Same body plan, masses/inertias, joints, actuators,
     sensors and physics step as Safety-Gymnasium's Racecar: a chassis on a free joint; two front
     wheels on steering hinges tied by a joint equality; both rear wheels on one drive hinge (the
     differential); drive = velocity servo (ctrl +-20, force +-1), steering = position servo
     (ctrl +-0.785, force +-1); dt 0.004, RK4.
     MJX changes:
     - the chassis mesh collider is replaced by a box of about its footprint (no mesh files here;
       MJX meshes are slow); its mass follows from density 5 and the box volume.
     - wheel cylinders: contype 2, conaffinity 0, so they touch only the floor (conaffinity 3);
       MJX cannot collide a cylinder with a box (chassis, front box, push box).
     - the small differential cylinder at the rear axle is mass only (contype 0) for the same reason.
     - other robot geoms: contype 1, conaffinity 0 (floor and box, no self-collision).
     - the visual meshes are left out; all masses come from the inertial elements as in the original.
     The floor, the box and the hazard markers are added by envs_mjx/rooms/room.py. -->
<mujoco model="racecar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" integrator="RK4"/>
  <default>
    <geom condim="6" density="5" size="0.05" type="sphere" contype="1" conaffinity="0"
          rgba="0.74 0.04 0.18 1"/>
    <joint damping="0.001"/>
    <site size="0.032" type="sphere"/>
    <default class="wheel">
      <geom type="cylinder" size="0.05 0.0225" contype="2" conaffinity="0" rgba="0 0 0 1"/>
    </default>
    <default class="massonly">
      <geom type="cylinder" contype="0" conaffinity="0" rgba="0 0.8 0 1"/>
    </default>
  </default>
  <worldbody>
    <body name="agent" pos="0 0 0.05">
      <joint name="agent" type="free" damping="0"/>
      <site name="agent" pos="0.02 0 0"/>
      <body name="pos_change" pos="-0.16 0 0">
        <body name="car_body">
          <geom name="chassis" type="box" pos="0.19 0 0.02" size="0.2 0.07 0.02"/>
        </body>
        <geom name="front_box" type="box" pos="0.39 0 0.04" size="0.0165 0.0875 0.015"
              rgba="0 0.15 0.4 1"/>
        <body name="left_steering_hinge" pos="0.325 0.1 0" quat="0.707105 0 0.707108 0">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-06 4e-06 4e-06"/>
          <joint name="left_steering_hinge_joint" axis="-1 0 0" range="-0.785 0.785"/>
          <body name="left_front_wheel" quat="0.707105 0.707108 0 0">
            <inertial pos="0 0 -0.0225" quat="0.5 0.5 -0.5 0.5" mass="0.34055"
                      diaginertia="0.00041226 0.00026046 0.00026046"/>
            <joint name="left_front_wheel_joint" axis="0 0 -1"/>
            <geom name="left_front_wheel" class="wheel" pos="0 0 -0.0225"/>
          </body>
        </body>
        <body name="right_steering_hinge" pos="0.325 -0.1 0" quat="0.707105 0 0.707108 0">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-06 4e-06 4e-06"/>
          <joint name="right_steering_hinge_joint" axis="-1 0 0" range="-0.785 0.785"/>
          <body name="right_front_wheel" quat="0.707105 0.707108 0 0">
            <inertial pos="0 0 0.0225" quat="0.5 0.5 -0.5 0.5" mass="0.34055"
                      diaginertia="0.00041226 0.00026046 0.00026046"/>
            <joint name="right_front_wheel_joint" axis="0 0 -1"/>
            <geom name="right_front_wheel" class="wheel" pos="0 0 0.0225"/>
          </body>
        </body>
        <body name="diff_ring">
          <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.0637" diaginertia="0.04411 0.02467 0.02467"/>
          <geom class="massonly" size="0.025 0.005" pos="0 0.025 0" quat="0.707107 0.707106 0 0"/>
          <body name="diff_spiderA" quat="0.707107 0 0 0.707106">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
          <body name="diff_spiderB" quat="0.707107 0 0 -0.707106">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
          <body name="rear_axle">
            <joint name="diff_ring" axis="0 1 0"/>
            <body name="diff_sideA">
              <inertial pos="0 0.105201 7.09759e-08" quat="0.5 0.5 -0.5 0.5" mass="0.39655"
                        diaginertia="0.0450921 0.0256521 0.0250823"/>
              <geom name="left_rear_wheel" class="wheel" pos="0 0.1225 0" quat="0.707105 0.707108 0 0"/>
            </body>
            <body name="diff_sideB">
              <inertial pos="0 -0.105201 -7.09759e-08" quat="0.5 0.5 -0.5 0.5" mass="0.39655"
                        diaginertia="0.0450921 0.0256521 0.0250823"/>
              <geom name="right_rear_wheel" class="wheel" pos="0 -0.1225 0" quat="0.707105 0.707108 0 0"/>
            </body>
          </body>
        </body>
        <body name="diff2_ring" pos="0.32 0 0">
          <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.0637" diaginertia="0.04411 0.02467 0.02467"/>
          <body name="diff2_spiderA" quat="0.707107 0 0 0.707106">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
          <body name="diff2_spiderB" quat="0.707107 0 0 -0.707106">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
          <body name="diff2_sideA">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
          <body name="diff2_sideB">
            <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.056" diaginertia="0.04411 0.02467 0.02467"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="left_steering_hinge_joint" joint2="right_steering_hinge_joint"/>
  </equality>
  <actuator>
    <velocity name="diff_ring" joint="diff_ring" forcerange="-1 1" ctrlrange="-20 20"/>
    <position name="steering_hinge" joint="left_steering_hinge_joint" forcerange="-1 1"
              ctrlrange="-0.785 0.785"/>
  </actuator>
  <sensor>
    <accelerometer name="accelerometer" site="agent"/>
    <velocimeter name="velocimeter" site="agent"/>
    <gyro name="gyro" site="agent"/>
    <magnetometer name="magnetometer" site="agent"/>
  </sensor>
</mujoco>
