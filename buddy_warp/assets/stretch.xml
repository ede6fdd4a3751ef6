<!-- Hello Robot Stretch (RE2-class), written for buddy-warp with primitive shapes only.
     Differential-drive base (two driven wheels, a passive caster sphere), a fixed mast, a lift
     carriage sliding on the mast and a telescoping arm of three sliding segments (the fixed outer
     tube plus three moving tubes, 0.52 m of reach in all) reaching out along -y, the robot's right,
     as on the real robot. Dimensions, joint ranges and masses follow the public robot description:
     wheels r 0.0508 m at y +-0.17035, caster at x -0.245, mast at (-0.067, 0.135), head at 1.33 m,
     lift range 1.1 m starting 0.195 m above the floor, gripper grasp centre 0.205 m beyond and
     0.169 m below the arm's last segment. The base body holds the base, the mast and the head.
     Position actuators drive the lift and the arm; velocity actuators drive the wheels. The caster
     stands for a free-swivelling wheel: low friction, with contact priority so that MuJoCo uses its
     friction rather than the floor's (the maximum of the two otherwise). -->
<mujoco model="stretch">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004166667" integrator="implicitfast"/>
  <default>
    <joint armature="0.02" damping="0.5"/>
    <geom friction="1.0 0.005 0.0001" condim="3"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0.0508">
      <freejoint name="root"/>
      <inertial pos="-0.082 0.017 0.152" mass="20.39" diaginertia="2.0 2.0 0.35"/>
      <geom name="base_box" type="box" pos="-0.11 0 0.055" size="0.17 0.15 0.085"/>
      <geom name="caster" type="sphere" pos="-0.245 0 -0.0188" size="0.032" friction="0.02 0.005 0.0001" priority="1"/>
      <geom name="mast" type="box" pos="-0.067 0.135 0.709" size="0.03 0.05 0.57"/>
      <geom name="head" type="box" pos="-0.03 0.10 1.31" size="0.06 0.09 0.05"/>
      <site name="head_site" pos="-0.03 0.10 1.31"/>
      <body name="left_wheel" pos="0 0.17035 0">
        <joint name="left_wheel" type="hinge" axis="0 1 0" damping="0.1" actuatorfrcrange="-20 20"/>
        <inertial pos="0 0 0" mass="0.2077" diaginertia="0.00015 0.00027 0.00015"/>
        <geom name="left_wheel" type="cylinder" size="0.0508 0.015" quat="0.7071068 0.7071068 0 0"/>
      </body>
      <body name="right_wheel" pos="0 -0.17035 0">
        <joint name="right_wheel" type="hinge" axis="0 1 0" damping="0.1" actuatorfrcrange="-20 20"/>
        <inertial pos="0 0 0" mass="0.2077" diaginertia="0.00015 0.00027 0.00015"/>
        <geom name="right_wheel" type="cylinder" size="0.0508 0.015" quat="0.7071068 0.7071068 0 0"/>
      </body>
      <body name="lift" pos="-0.1044 0.135 0.1442">
        <joint name="lift" type="slide" axis="0 0 1" range="0 1.1" actuatorfrcrange="-200 200"/>
        <inertial pos="0 -0.06 0.02" mass="2.223" diaginertia="0.02 0.005 0.02"/>
        <geom name="carriage" type="box" pos="0 0 0.02" size="0.05 0.07 0.06"/>
        <geom name="arm_tube" type="box" pos="0 -0.10 0" size="0.022 0.155 0.022"/>
        <body name="arm_1" pos="0 -0.2677 0">
          <joint name="arm_1" type="slide" axis="0 -1 0" range="0 0.1733" actuatorfrcrange="-100 100"/>
          <inertial pos="0 0.12 0" mass="0.2125" diaginertia="0.002 0.0001 0.002"/>
          <geom name="arm_1" type="box" pos="0 0.12 0" size="0.019 0.12 0.019"/>
          <body name="arm_2" pos="0 -0.013 0">
            <joint name="arm_2" type="slide" axis="0 -1 0" range="0 0.1733" actuatorfrcrange="-100 100"/>
            <inertial pos="0 0.12 0" mass="0.1790" diaginertia="0.002 0.0001 0.002"/>
            <geom name="arm_2" type="box" pos="0 0.12 0" size="0.016 0.12 0.016"/>
            <body name="arm_3" pos="0 -0.013 0">
              <joint name="arm_3" type="slide" axis="0 -1 0" range="0 0.1733" actuatorfrcrange="-100 100"/>
              <inertial pos="0.03 -0.05 -0.06" mass="0.788" diaginertia="0.004 0.003 0.003"/>
              <geom name="arm_3" type="box" pos="0 0.12 0" size="0.013 0.12 0.013"/>
              <geom name="wrist" type="box" pos="0.083 0 -0.015" size="0.02 0.02 0.03"/>
              <geom name="gripper" type="box" pos="0.083 -0.10 -0.10" size="0.025 0.11 0.04"/>
              <site name="grasp_center" pos="0.083 -0.2054 -0.169"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left_wheel" joint="left_wheel" kv="10"/>
    <velocity name="right_wheel" joint="right_wheel" kv="10"/>
    <position name="lift" joint="lift" kp="8000" kv="400"/>
    <position name="arm_1" joint="arm_1" kp="1000" kv="60"/>
    <position name="arm_2" joint="arm_2" kp="1000" kv="60"/>
    <position name="arm_3" joint="arm_3" kp="1000" kv="60"/>
  </actuator>
  <keyframe>
    <key name="neutral" qpos="0 0 0.0508 1 0 0 0  0 0  0.5  0.05 0.05 0.05"/>
  </keyframe>
</mujoco>
