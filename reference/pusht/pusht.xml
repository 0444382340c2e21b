<!--
  PushT, a top-down planar pushing task (MuJoCo model).

  A point pusher (sphere on x/y slide joints, velocity actuators) pushes a
  T-shaped block (x/y slide joints + yaw hinge, no z freedom) onto a fixed
  target pose at the origin with yaw 0. The table is drawn but never collides:
  sliding friction is emulated by joint frictionloss + damping, which makes
  the motion planar and quasi-static.

  Units: metres, kilograms, seconds. The block frame origin is (within 0.4 mm)
  the centroid of the T, so "block at (0, 0), yaw 0" is the dashed target
  outline: bar y in [0.0175, 0.0675], stem y in [-0.1325, 0.0175].
-->
<mujoco model="pusht">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <!-- Everything that collides uses bit 1; the table uses none. -->
    <geom contype="1" conaffinity="1" condim="3" friction="0.5 0.005 0.0001"/>
  </default>

  <worldbody>
    <geom name="table" type="plane" size="0.45 0.45 0.01" contype="0" conaffinity="0"
          rgba="0.92 0.92 0.88 1"/>
    <!-- Walls: inner faces at +-0.41 m. -->
    <geom name="wall_px" type="box" pos="0.42 0 0.03" size="0.01 0.43 0.03" rgba="0.5 0.5 0.5 1"/>
    <geom name="wall_nx" type="box" pos="-0.42 0 0.03" size="0.01 0.43 0.03" rgba="0.5 0.5 0.5 1"/>
    <geom name="wall_py" type="box" pos="0 0.42 0.03" size="0.43 0.01 0.03" rgba="0.5 0.5 0.5 1"/>
    <geom name="wall_ny" type="box" pos="0 -0.42 0.03" size="0.43 0.01 0.03" rgba="0.5 0.5 0.5 1"/>

    <body name="block" pos="0 0 0.02">
      <!-- Slides first, hinge last: the slide axes stay fixed in the world and
           the hinge turns the T about its own origin. -->
      <joint name="block_x" type="slide" axis="1 0 0" frictionloss="1.2" damping="4"/>
      <joint name="block_y" type="slide" axis="0 1 0" frictionloss="1.2" damping="4"/>
      <!-- Same per-area friction as the slides, integrated over the T's area:
           torque = force x (mean lever 0.065 m) for Coulomb, and
           damping x (polar radius of gyration 0.073 m)^2 for viscous. With the
           slide values (1.2, 4) on the hinge the pusher (<= 30 N at 0.1 m)
           could barely turn the T at all. -->
      <joint name="block_yaw" type="hinge" axis="0 0 1" frictionloss="0.08" damping="0.0214"/>
      <geom name="bar" type="box" pos="0 0.0425 0" size="0.1 0.025 0.015" density="1000"
            rgba="0.35 0.5 0.8 1"/>
      <geom name="stem" type="box" pos="0 -0.0575 0" size="0.025 0.075 0.015" density="1000"
            rgba="0.35 0.5 0.8 1"/>
    </body>

    <!-- The pusher's friction (1.2; MuJoCo takes the larger of the pair) keeps a push up to
         50 deg off a face normal from sliding, so the expert can push along any direction
         on the T's axis-aligned faces instead of snapping to the axes; a snapped direction
         jumps where it changes axis, and those jumps cost a cloned policy dearly. -->
    <body name="pusher" pos="0 0 0.02">
      <joint name="pusher_x" type="slide" axis="1 0 0"/>
      <joint name="pusher_y" type="slide" axis="0 1 0"/>
      <geom name="pusher" type="sphere" size="0.015" mass="0.2" friction="1.2 0.005 0.0001" rgba="0.85 0.3 0.25 1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl is the commanded pusher velocity in m/s (the env clips actions to [-1, 1]). -->
    <velocity name="pusher_vx" joint="pusher_x" kv="20" ctrlrange="-1 1" forcerange="-30 30"/>
    <velocity name="pusher_vy" joint="pusher_y" kv="20" ctrlrange="-1 1" forcerange="-30 30"/>
  </actuator>
</mujoco>
