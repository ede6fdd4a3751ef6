<!-- Go2Ar: a Unitree Go2-class quadruped with a six-revolute ARX5-class arm on its back, written for
     buddy-warp with primitive shapes only. Leg geometry, joint ranges, masses and inertias follow the
     public Go2 description (trunk 6.92 kg, hip offsets (+-0.1934, +-0.0465), thigh offset 0.0955,
     thigh and calf 0.213 m, foot sphere r 0.022; hip +-1.047, front thigh -1.571..3.491, rear thigh
     -0.524..4.538, calf -2.723..-0.838 rad; torque 23.7 N m, calf 45.4 N m). The arm follows the
     public ARX5 (X5) description, re-expressed without its frame flips: waist yaw 0.0603 m above the
     mount, shoulder pitch 0.0402 m higher, upper arm 0.264 m, forearm 0.245 m (+0.056 m), wrist pitch,
     wrist yaw, wrist roll and a 0.185 m tool, ~0.72 m reach; its base mass is lumped into the trunk.
     Every joint has a position actuator. The keyframe "neutral" is the standing pose with the upper
     arm up and the forearm level, pointing forward. -->
<mujoco model="go2ar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004166667" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 1 0" armature="0.01" damping="0.2"/>
    <geom friction="0.8 0.005 0.0001" condim="3"/>
    <default class="abduction">
      <joint axis="1 0 0" range="-1.0472 1.0472" actuatorfrcrange="-23.7 23.7"/>
    </default>
    <default class="front_thigh">
      <joint range="-1.5708 3.4907" actuatorfrcrange="-23.7 23.7"/>
    </default>
    <default class="back_thigh">
      <joint range="-0.5236 4.5379" actuatorfrcrange="-23.7 23.7"/>
    </default>
    <default class="calf">
      <joint range="-2.7227 -0.83776" actuatorfrcrange="-45.43 45.43"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.022" pos="-0.002 0 -0.213" friction="0.8 0.02 0.01"/>
    </default>
    <default class="arm_big">
      <joint actuatorfrcrange="-30 30"/>
    </default>
    <default class="arm_wrist">
      <joint actuatorfrcrange="-10 10"/>
    </default>
    <default class="leg_drive">
      <position kp="150" kv="3"/>
    </default>
    <default class="arm_drive">
      <position kp="150" kv="5"/>
    </default>
    <default class="wrist_drive">
      <position kp="30" kv="1"/>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.29">
      <freejoint name="root"/>
      <inertial pos="0.0186 0 -0.002" mass="7.349" diaginertia="0.0255 0.1 0.109"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057"/>
      <geom name="head" type="sphere" size="0.05" pos="0.285 0 0.01"/>
      <geom name="arm_mount" type="cylinder" size="0.035 0.03" pos="-0.02 0 0.087"/>
      <site name="head_site" pos="0.285 0 0.01"/>
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <joint name="FL_hip" class="abduction"/>
        <inertial pos="-0.0054 0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000596 0.000884"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.08 0" quat="0.7071068 0.7071068 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <joint name="FL_thigh" class="front_thigh"/>
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152" diaginertia="0.00595 0.00584 0.00088"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <joint name="FL_calf" class="calf"/>
            <inertial pos="0.0063 0 -0.1414" mass="0.241" diaginertia="0.00149 0.00146 0.000053"/>
            <geom type="capsule" fromto="0.008 0 -0.005 0.02 0 -0.18" size="0.012"/>
            <geom name="FL_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <joint name="FR_hip" class="abduction"/>
        <inertial pos="-0.0054 -0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000596 0.000884"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.08 0" quat="0.7071068 0.7071068 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <joint name="FR_thigh" class="front_thigh"/>
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152" diaginertia="0.00595 0.00584 0.00088"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <joint name="FR_calf" class="calf"/>
            <inertial pos="0.0063 0 -0.1414" mass="0.241" diaginertia="0.00149 0.00146 0.000053"/>
            <geom type="capsule" fromto="0.008 0 -0.005 0.02 0 -0.18" size="0.012"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <joint name="RL_hip" class="abduction"/>
        <inertial pos="0.0054 0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000596 0.000884"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.08 0" quat="0.7071068 0.7071068 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <joint name="RL_thigh" class="back_thigh"/>
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152" diaginertia="0.00595 0.00584 0.00088"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <joint name="RL_calf" class="calf"/>
            <inertial pos="0.0063 0 -0.1414" mass="0.241" diaginertia="0.00149 0.00146 0.000053"/>
            <geom type="capsule" fromto="0.008 0 -0.005 0.02 0 -0.18" size="0.012"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <joint name="RR_hip" class="abduction"/>
        <inertial pos="0.0054 -0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000596 0.000884"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.08 0" quat="0.7071068 0.7071068 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <joint name="RR_thigh" class="back_thigh"/>
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152" diaginertia="0.00595 0.00584 0.00088"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <joint name="RR_calf" class="calf"/>
            <inertial pos="0.0063 0 -0.1414" mass="0.241" diaginertia="0.00149 0.00146 0.000053"/>
            <geom type="capsule" fromto="0.008 0 -0.005 0.02 0 -0.18" size="0.012"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="arm_link1" pos="-0.02 0 0.1173">
        <joint name="arm_1" class="arm_big" axis="0 0 1" range="-3.1 3.1"/>
        <inertial pos="0.0057 0 0.0175" mass="0.064" diaginertia="0.00008 0.00003 0.00007"/>
        <geom type="cylinder" size="0.03 0.02" pos="0.01 0 0.02"/>
        <body name="arm_link2" pos="0.02 0 0.0402">
          <joint name="arm_2" class="arm_big" axis="0 1 0" range="0 3.14"/>
          <inertial pos="-0.1323 0 0" mass="1.165" diaginertia="0.00057 0.0367 0.0368"/>
          <geom type="capsule" fromto="0 0 0 -0.264 0 0" size="0.025"/>
          <body name="arm_link3" pos="-0.264 0 0">
            <joint name="arm_3" class="arm_big" axis="0 -1 0" range="0 3.14"/>
            <inertial pos="0.191 0 0.053" mass="0.546" diaginertia="0.0018 0.0249 0.0233"/>
            <geom type="capsule" fromto="0 0 0 0.245 0 0.056" size="0.02"/>
            <body name="arm_link4" pos="0.245 0 0.056">
              <joint name="arm_4" class="arm_wrist" axis="0 -1 0" range="-1.5708 1.5708"/>
              <inertial pos="0.031 -0.0066 0.031" mass="0.081" diaginertia="0.00018 0.00021 0.00011"/>
              <geom type="capsule" fromto="0 0 0 0.066 0 0.06" size="0.022"/>
              <body name="arm_link5" pos="0.06575 0.001 0.0825">
                <joint name="arm_5" class="arm_wrist" axis="0 0 -1" range="-1.67 1.67"/>
                <inertial pos="0.004 0 -0.051" mass="0.655" diaginertia="0.00255 0.00255 0.00027"/>
                <geom type="cylinder" size="0.02 0.03" pos="0.01 0 -0.04"/>
                <body name="arm_link6" pos="0.02845 0 -0.0825">
                  <joint name="arm_6" class="arm_wrist" axis="1 0 0" range="-1.57 1.57"/>
                  <inertial pos="0.054 0.007 -0.019" mass="0.14" diaginertia="0.0023 0.006 0.0053"/>
                  <geom type="capsule" fromto="0.02 0 0 0.165 0 0" size="0.025"/>
                  <site name="tool" pos="0.185 0 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position class="leg_drive" name="FL_hip" joint="FL_hip"/>
    <position class="leg_drive" name="FL_thigh" joint="FL_thigh"/>
    <position class="leg_drive" name="FL_calf" joint="FL_calf"/>
    <position class="leg_drive" name="FR_hip" joint="FR_hip"/>
    <position class="leg_drive" name="FR_thigh" joint="FR_thigh"/>
    <position class="leg_drive" name="FR_calf" joint="FR_calf"/>
    <position class="leg_drive" name="RL_hip" joint="RL_hip"/>
    <position class="leg_drive" name="RL_thigh" joint="RL_thigh"/>
    <position class="leg_drive" name="RL_calf" joint="RL_calf"/>
    <position class="leg_drive" name="RR_hip" joint="RR_hip"/>
    <position class="leg_drive" name="RR_thigh" joint="RR_thigh"/>
    <position class="leg_drive" name="RR_calf" joint="RR_calf"/>
    <position class="arm_drive" name="arm_1" joint="arm_1"/>
    <position class="arm_drive" name="arm_2" joint="arm_2"/>
    <position class="arm_drive" name="arm_3" joint="arm_3"/>
    <position class="wrist_drive" name="arm_4" joint="arm_4"/>
    <position class="wrist_drive" name="arm_5" joint="arm_5"/>
    <position class="wrist_drive" name="arm_6" joint="arm_6"/>
  </actuator>
  <keyframe>
    <key name="neutral" qpos="0 0 0.2856 1 0 0 0  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 1.5708 1.5708 0 0 0"/>
  </keyframe>
</mujoco>
