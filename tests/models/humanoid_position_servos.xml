<mujoco model="humanoid_position_servos">
  <compiler angle="radian"/>

  <option timestep="0.001">
    <flag eulerdamp="disable"/>
  </option>

  <size nkey="1"/>

  <visual>
    <global azimuth="140" elevation="-15"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <joint armature="0.05" damping="0.2" limited="true"/>
    <default class="leg">
      <joint armature="0.08" damping="0.3"/>
    </default>
    <default class="ankle"/>
    <default class="arm">
      <joint armature="0.02" damping="0.1"/>
    </default>
    <default class="small">
      <joint armature="0.01" damping="0.1"/>
    </default>
    <default class="vis">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="col">
      <geom conaffinity="0"/>
    </default>
    <default class="contact">
      <site group="3" rgba="1 0.2 0.2 1"/>
    </default>
    <default class="fall">
      <site group="3" rgba="1 0.85 0.1 1"/>
    </default>
  </default>

  <asset>
    <texture type="skybox" colorspace="auto" name="sky" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25" width="256" height="1536"/>
    <texture type="2d" colorspace="auto" name="grid" builtin="checker" mark="edge" rgb1="0.82 0.82 0.8" rgb2="0.68 0.7 0.72" markrgb="0.5 0.5 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true" reflectance="0.1"/>
    <material name="torso" rgba="0.16 0.33 0.6 1"/>
    <material name="pelvis" rgba="0.2 0.22 0.28 1"/>
    <material name="limb" rgba="0.85 0.86 0.88 1"/>
    <material name="joint" rgba="0.25 0.27 0.32 1"/>
    <material name="foot" rgba="0.12 0.12 0.14 1"/>
    <material name="skin" rgba="0.95 0.62 0.25 1"/>
  </asset>

  <worldbody>
    <geom name="floor" size="0 0 0.05" type="plane" material="grid"/>
    <camera name="front" quat="0.546835 0.448298 0.448298 0.546835" pos="3 0 1.1" mode="trackcom"/>
    <light name="sun" pos="0 0 4" dir="0.282216 0.188144 -0.940721" diffuse="0.8 0.8 0.8" specular="0.2 0.2 0.2" type="directional"/>
    <light name="fill" castshadow="false" pos="2 -2 3" dir="-0.57735 0.57735 -0.57735" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <body name="base" pos="0 0 0.82">
      <inertial pos="0 0 0.160256" mass="19.5" diaginertia="0.560065 0.475565 0.181867"/>
      <joint name="root" type="free" armature="0" damping="0"/>
      <geom name="pelvis_geom" class="col" size="0.08 0.13 0.07" type="box" material="pelvis"/>
      <geom name="torso_geom" class="col" size="0.09 0.15 0.18" pos="0 0 0.25" type="box" material="torso"/>
      <site name="fall_pelvis" class="fall" size="0.012" pos="0 0 -0.07"/>
      <site name="imu" class="fall" size="0.01" rgba="0.1 0.9 0.1 1"/>
      <body name="l_hip_yaw_link" pos="0 0.09 -0.1">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.000486 0.000486 0.000486"/>
        <joint name="l_hip_yaw" class="leg" range="-0.6 0.6"/>
        <geom class="vis" size="0.045" material="joint"/>
        <body name="l_hip_roll_link">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000444279 0.00130137 0.00130137"/>
          <joint name="l_hip_roll" class="leg" range="-0.4 0.8" axis="1 0 0"/>
          <geom class="vis" size="0.04 0.045" quat="0.707107 0 -0.707107 0" type="capsule" material="joint"/>
          <body name="l_thigh">
            <inertial pos="0 0 -0.16" mass="3.5" diaginertia="0.0355174 0.0355174 0.00506082"/>
            <joint name="l_hip_pitch" class="leg" range="-2 0.6" axis="0 1 0"/>
            <geom class="vis" size="0.055 0.13" pos="0 0 -0.16" type="capsule" material="limb"/>
            <body name="l_shank" pos="0 0 -0.32">
              <inertial pos="0 0 -0.14625" mass="2.2" diaginertia="0.0230646 0.0230646 0.00214795"/>
              <joint name="l_knee" class="leg" range="-0.05 2.4" axis="0 1 0"/>
              <geom name="l_knee_geom" class="col" size="0.05" material="joint"/>
              <geom class="vis" size="0.045 0.125" pos="0 0 -0.165" type="capsule" material="limb"/>
              <site name="fall_l_knee" class="fall" size="0.012" pos="0.05 0 0"/>
              <body name="l_ankle_link" pos="0 0 -0.32">
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.000506303 0.000166909 0.000506303"/>
                <joint name="l_ankle_pitch" class="ankle" range="-1 0.8" axis="0 1 0"/>
                <geom class="vis" size="0.03 0.035" quat="0.707107 0.707107 0 0" type="capsule" material="joint"/>
                <body name="l_foot">
                  <inertial pos="0.0166667 0 -0.05875" quat="0 0.718928 0 0.695085" mass="1.2" diaginertia="0.00538575 0.00458024 0.00167602"/>
                  <joint name="l_ankle_roll" class="ankle" range="-0.4 0.4" axis="1 0 0"/>
                  <geom class="vis" size="0.03 0.0225" pos="0 0 -0.0275" type="capsule" material="joint"/>
                  <geom name="l_sole" class="col" size="0.11 0.06 0.015" pos="0.02 0 -0.065" type="box" material="foot"/>
                  <site name="contact_l_1" class="contact" size="0.008" pos="0.13 0.06 -0.08"/>
                  <site name="contact_l_2" class="contact" size="0.008" pos="0.13 -0.06 -0.08"/>
                  <site name="contact_l_3" class="contact" size="0.008" pos="-0.09 -0.06 -0.08"/>
                  <site name="contact_l_4" class="contact" size="0.008" pos="-0.09 0.06 -0.08"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="r_hip_yaw_link" pos="0 -0.09 -0.1">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.000486 0.000486 0.000486"/>
        <joint name="r_hip_yaw" class="leg" range="-0.6 0.6"/>
        <geom class="vis" size="0.045" material="joint"/>
        <body name="r_hip_roll_link">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000444279 0.00130137 0.00130137"/>
          <joint name="r_hip_roll" class="leg" range="-0.8 0.4" axis="1 0 0"/>
          <geom class="vis" size="0.04 0.045" quat="0.707107 0 -0.707107 0" type="capsule" material="joint"/>
          <body name="r_thigh">
            <inertial pos="0 0 -0.16" mass="3.5" diaginertia="0.0355174 0.0355174 0.00506082"/>
            <joint name="r_hip_pitch" class="leg" range="-2 0.6" axis="0 1 0"/>
            <geom class="vis" size="0.055 0.13" pos="0 0 -0.16" type="capsule" material="limb"/>
            <body name="r_shank" pos="0 0 -0.32">
              <inertial pos="0 0 -0.14625" mass="2.2" diaginertia="0.0230646 0.0230646 0.00214795"/>
              <joint name="r_knee" class="leg" range="-0.05 2.4" axis="0 1 0"/>
              <geom name="r_knee_geom" class="col" size="0.05" material="joint"/>
              <geom class="vis" size="0.045 0.125" pos="0 0 -0.165" type="capsule" material="limb"/>
              <site name="fall_r_knee" class="fall" size="0.012" pos="0.05 0 0"/>
              <body name="r_ankle_link" pos="0 0 -0.32">
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.000506303 0.000166909 0.000506303"/>
                <joint name="r_ankle_pitch" class="ankle" range="-1 0.8" axis="0 1 0"/>
                <geom class="vis" size="0.03 0.035" quat="0.707107 0.707107 0 0" type="capsule" material="joint"/>
                <body name="r_foot">
                  <inertial pos="0.0166667 0 -0.05875" quat="0 0.718928 0 0.695085" mass="1.2" diaginertia="0.00538575 0.00458024 0.00167602"/>
                  <joint name="r_ankle_roll" class="ankle" range="-0.4 0.4" axis="1 0 0"/>
                  <geom class="vis" size="0.03 0.0225" pos="0 0 -0.0275" type="capsule" material="joint"/>
                  <geom name="r_sole" class="col" size="0.11 0.06 0.015" pos="0.02 0 -0.065" type="box" material="foot"/>
                  <site name="contact_r_1" class="contact" size="0.008" pos="0.13 0.06 -0.08"/>
                  <site name="contact_r_2" class="contact" size="0.008" pos="0.13 -0.06 -0.08"/>
                  <site name="contact_r_3" class="contact" size="0.008" pos="-0.09 -0.06 -0.08"/>
                  <site name="contact_r_4" class="contact" size="0.008" pos="-0.09 0.06 -0.08"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="l_shoulder_pitch_link" pos="0 0.19 0.38">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000243 0.000243 0.000243"/>
        <joint name="l_shoulder_pitch" class="arm" range="-3.1 1.2" axis="0 1 0"/>
        <geom class="vis" size="0.045" material="joint"/>
        <body name="l_shoulder_roll_link">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.000170211 0.000506132 0.000506132"/>
          <joint name="l_shoulder_roll" class="arm" range="-0.3 2.6" axis="1 0 0"/>
          <geom class="vis" size="0.035 0.04" quat="0.707107 0 -0.707107 0" type="capsule" material="joint"/>
          <body name="l_upper_arm">
            <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.00600754 0.00600754 0.000916114"/>
            <joint name="l_shoulder_yaw" class="arm" range="-1.6 1.6"/>
            <geom class="vis" size="0.04 0.09" pos="0 0 -0.12" type="capsule" material="limb"/>
            <body name="l_forearm" pos="0 0 -0.24">
              <inertial pos="0 0 -0.105" mass="0.8" diaginertia="0.00341774 0.00341774 0.000468892"/>
              <joint name="l_elbow" class="arm" range="-2.5 0.05" axis="0 1 0"/>
              <geom class="vis" size="0.035 0.085" pos="0 0 -0.105" type="capsule" material="limb"/>
              <body name="l_hand" pos="0 0 -0.22">
                <inertial pos="0 0 -0.04" mass="0.3" diaginertia="0.000192 0.000192 0.000192"/>
                <joint name="l_wrist_yaw" class="small" range="-1.6 1.6"/>
                <geom name="l_hand_geom" class="col" size="0.04" pos="0 0 -0.04" material="skin"/>
                <site name="fall_l_hand" class="fall" size="0.012" pos="0 0 -0.04"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="r_shoulder_pitch_link" pos="0 -0.19 0.38">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000243 0.000243 0.000243"/>
        <joint name="r_shoulder_pitch" class="arm" range="-3.1 1.2" axis="0 1 0"/>
        <geom class="vis" size="0.045" material="joint"/>
        <body name="r_shoulder_roll_link">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.000170211 0.000506132 0.000506132"/>
          <joint name="r_shoulder_roll" class="arm" range="-2.6 0.3" axis="1 0 0"/>
          <geom class="vis" size="0.035 0.04" quat="0.707107 0 -0.707107 0" type="capsule" material="joint"/>
          <body name="r_upper_arm">
            <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.00600754 0.00600754 0.000916114"/>
            <joint name="r_shoulder_yaw" class="arm" range="-1.6 1.6"/>
            <geom class="vis" size="0.04 0.09" pos="0 0 -0.12" type="capsule" material="limb"/>
            <body name="r_forearm" pos="0 0 -0.24">
              <inertial pos="0 0 -0.105" mass="0.8" diaginertia="0.00341774 0.00341774 0.000468892"/>
              <joint name="r_elbow" class="arm" range="-2.5 0.05" axis="0 1 0"/>
              <geom class="vis" size="0.035 0.085" pos="0 0 -0.105" type="capsule" material="limb"/>
              <body name="r_hand" pos="0 0 -0.22">
                <inertial pos="0 0 -0.04" mass="0.3" diaginertia="0.000192 0.000192 0.000192"/>
                <joint name="r_wrist_yaw" class="small" range="-1.6 1.6"/>
                <geom name="r_hand_geom" class="col" size="0.04" pos="0 0 -0.04" material="skin"/>
                <site name="fall_r_hand" class="fall" size="0.012" pos="0 0 -0.04"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="head" pos="0 0 0.45">
        <inertial pos="0 0 0.103438" mass="3.2" diaginertia="0.0142914 0.0142914 0.0121107"/>
        <joint name="neck_yaw" class="small" range="-1.2 1.2"/>
        <geom class="vis" size="0.035 0.025" pos="0 0 0.005" quat="0 1 0 0" type="capsule" material="joint"/>
        <geom name="head_geom" class="col" size="0.1" pos="0 0 0.11" material="skin"/>
        <site name="fall_head" class="fall" size="0.012" pos="0 0 0.21"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="l_hip_yaw" joint="l_hip_yaw" ctrlrange="-0.6 0.6" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_hip_roll" joint="l_hip_roll" ctrlrange="-0.4 0.8" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_hip_pitch" joint="l_hip_pitch" ctrlrange="-2 0.6" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_knee" joint="l_knee" ctrlrange="-0.05 2.4" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_ankle_pitch" joint="l_ankle_pitch" ctrlrange="-1 0.8" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_ankle_roll" joint="l_ankle_roll" ctrlrange="-0.4 0.4" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_hip_yaw" joint="r_hip_yaw" ctrlrange="-0.6 0.6" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_hip_roll" joint="r_hip_roll" ctrlrange="-0.8 0.4" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_hip_pitch" joint="r_hip_pitch" ctrlrange="-2 0.6" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_knee" joint="r_knee" ctrlrange="-0.05 2.4" ctrllimited="true" forcelimited="true" forcerange="-150 150" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_ankle_pitch" joint="r_ankle_pitch" ctrlrange="-1 0.8" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="r_ankle_roll" joint="r_ankle_roll" ctrlrange="-0.4 0.4" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="300" biasprm="0 -300 -10"/>
    <general name="l_shoulder_pitch" joint="l_shoulder_pitch" ctrlrange="-3.1 1.2" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="l_shoulder_roll" joint="l_shoulder_roll" ctrlrange="-0.3 2.6" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="l_shoulder_yaw" joint="l_shoulder_yaw" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="l_elbow" joint="l_elbow" ctrlrange="-2.5 0.05" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="l_wrist_yaw" joint="l_wrist_yaw" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-10 10" input="pos" biastype="affine" gainprm="20" biasprm="0 -20 -0.5"/>
    <general name="r_shoulder_pitch" joint="r_shoulder_pitch" ctrlrange="-3.1 1.2" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="r_shoulder_roll" joint="r_shoulder_roll" ctrlrange="-2.6 0.3" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="r_shoulder_yaw" joint="r_shoulder_yaw" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="r_elbow" joint="r_elbow" ctrlrange="-2.5 0.05" ctrllimited="true" forcelimited="true" forcerange="-40 40" input="pos" biastype="affine" gainprm="100" biasprm="0 -100 -3"/>
    <general name="r_wrist_yaw" joint="r_wrist_yaw" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-10 10" input="pos" biastype="affine" gainprm="20" biasprm="0 -20 -0.5"/>
    <general name="neck_yaw" joint="neck_yaw" ctrlrange="-1.2 1.2" ctrllimited="true" forcelimited="true" forcerange="-10 10" input="pos" biastype="affine" gainprm="20" biasprm="0 -20 -0.5"/>
  </actuator>

  <keyframe>
    <key name="stand" qpos="0 0 0.807243 1 0 0 0 0 0 -0.2 0.4 -0.2 0 0 0 -0.2 0.4 -0.2 0 0 0.1 0 -0.3 0 0 -0.1 0 -0.3 0 0"/>
  </keyframe>
</mujoco>
