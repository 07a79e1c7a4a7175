<!-- simdepth differential-drive robot with a stereo camera rig on a mast.
     Frame: x forward, y left, z up; origin on the ground between the wheels.
     cam2 (left) and cam3 (right, 0.20 m baseline) look along +x; envs.robot rescales
     the mast height, baseline and field of view for a scene. -->
<mujoco model="simdepth_diffdrive">
  <compiler angle="radian"/>
  <default>
    <default class="robot">
      <geom contype="1" conaffinity="1" friction="1.0 0.005 0.0001" rgba="0.25 0.3 0.55 1"/>
      <joint damping="0.02" armature="0.01"/>
    </default>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0" childclass="robot">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.20 0.14 0.05" pos="0 0 0.11" mass="6"/>
      <geom name="mast" type="cylinder" size="0.015 0.55" pos="0.10 0 0.70" mass="0.2" rgba="0.6 0.6 0.6 1"/>
      <geom name="caster" type="sphere" size="0.035" pos="-0.16 0 0.035" mass="0.1"
            friction="0.001 0.0001 0.0001" condim="1"/>
      <body name="wheel_left" pos="0 0.17 0.07">
        <joint name="wheel_left" type="hinge" axis="0 1 0"/>
        <geom name="wheel_left" type="cylinder" size="0.07 0.02" quat="0.70710678 0.70710678 0 0"
              mass="0.4" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="wheel_right" pos="0 -0.17 0.07">
        <joint name="wheel_right" type="hinge" axis="0 1 0"/>
        <geom name="wheel_right" type="cylinder" size="0.07 0.02" quat="0.70710678 0.70710678 0 0"
              mass="0.4" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="camera_mount" pos="0.12 0 1.25">
        <geom name="camera_box" type="box" size="0.03 0.13 0.025" mass="0.2" rgba="0.1 0.1 0.1 1"
              contype="0" conaffinity="0" group="3"/>
        <camera name="cam2" pos="0.035 0.10 0" xyaxes="0 -1 0 0 0 1" fovy="50"/>
        <camera name="cam3" pos="0.035 -0.10 0" xyaxes="0 -1 0 0 0 1" fovy="50"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- Wheel angular-velocity servos, rad/s. -->
    <velocity name="wheel_left" joint="wheel_left" kv="0.5" ctrlrange="-20 20" ctrllimited="true"/>
    <velocity name="wheel_right" joint="wheel_right" kv="0.5" ctrlrange="-20 20" ctrllimited="true"/>
  </actuator>
</mujoco>
