<!--
  jaxsim built-in humanoid.

  A ~45 kg, ~1.47 m humanoid built like Fig. 1 of the seed paper: ONE free-floating base link
  (pelvis + torso, free joint "root"), and four limbs plus a head attached directly to it.
    legs  (6 DoF each): hip yaw (z), hip roll (x), hip pitch (y), knee (y), ankle pitch (y), ankle roll (x)
    arms  (5 DoF each): shoulder pitch (y), shoulder roll (x), shoulder yaw (z), elbow (y), wrist yaw (z)
    head  (1 DoF):      neck yaw (z)
  nq = 7 + 23 = 30, nv = 6 + 23 = 29, nu = 23.

  Conventions (all body frames are parallel to the base frame at q = 0; x forward, y left, z up):
    hip pitch < 0 swings the thigh forward; knee > 0 bends the knee (shank swings back);
    ankle pitch < 0 pitches the toes up; elbow < 0 bends the forearm forward;
    left hip/shoulder roll > 0 is abduction (right: < 0).
  Legs stretched (q = 0) put the sole bottoms 0.82 m below the base origin; the "stand" keyframe
  bends hip/knee/ankle by -0.2/0.4/-0.2 rad, which keeps the soles flat.

  Soles: 0.22 x 0.12 x 0.03 m boxes, their centre 0.02 m ahead of the ankle axis, bottom 0.08 m
  below it. Sites contact_{l,r}_{1..4} sit exactly at the four bottom corners (1 front-left,
  2 front-right, 3 back-right, 4 back-left): the paper's four spring-damper points per sole.
  Sites fall_{l_knee,r_knee,l_hand,r_hand,pelvis,head} mark knee front, hand centre, pelvis
  bottom and head top, for fall detection.

  Inertials: each body's explicit <inertial> is the exact inertia of its own geoms taken as
  uniform solids (boxes, spheres, solid capsules) of the chosen segment masses, composed with the
  parallel-axis theorem (base 19.5 kg, thigh 3.5, shank 2.2, foot 1.2, upper arm 1.2, forearm 0.8,
  head 3.2 kg; 45.5 kg in all). Edit masses and inertias together.

  Collisions: only the soles, knee spheres, hand spheres, the head sphere, the pelvis box and
  the torso box (class "col": contype 1, conaffinity 0) touch the floor (contype 1,
  conaffinity 1); robot geoms never collide with each other, and all other geoms (class "vis")
  collide with nothing. jaxsim's contact points: the soles' contact_* sites (the paper's
  points, which replace the sole boxes' corners), the pelvis and torso box corners, and the
  knee, hand and head spheres: a fallen robot lands on its body, not through the floor.
  Kept to what MJX supports: plane/box/sphere/capsule geoms, hinge + free joints, motors.
-->
<mujoco model="jaxsim_humanoid">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag eulerdamp="disable"/>
  </option>

  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <global azimuth="140" elevation="-15"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.68 0.7 0.72" width="512" height="512" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true" reflectance="0.1"/>
    <material name="torso" rgba="0.16 0.33 0.6 1"/>
    <material name="pelvis" rgba="0.2 0.22 0.28 1"/>
    <material name="limb" rgba="0.85 0.86 0.88 1"/>
    <material name="joint" rgba="0.25 0.27 0.32 1"/>
    <material name="foot" rgba="0.12 0.12 0.14 1"/>
    <material name="skin" rgba="0.95 0.62 0.25 1"/>
  </asset>

  <default>
    <joint type="hinge" limited="true" damping="0.2" armature="0.05"/>
    <geom condim="3" friction="1 0.005 0.0001"/>
    <default class="leg">
      <joint damping="0.3" armature="0.08"/>
    </default>
    <default class="ankle">
      <joint damping="0.2" armature="0.05"/>
    </default>
    <default class="arm">
      <joint damping="0.1" armature="0.02"/>
    </default>
    <default class="small">
      <joint damping="0.1" armature="0.01"/>
    </default>
    <default class="vis">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="col">
      <geom contype="1" conaffinity="0" group="0"/>
    </default>
    <default class="contact">
      <site type="sphere" rgba="1 0.2 0.2 1" group="3"/>
    </default>
    <default class="fall">
      <site type="sphere" rgba="1 0.85 0.1 1" group="3"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 4" dir="0.3 0.2 -1" directional="true" diffuse="0.8 0.8 0.8" specular="0.2 0.2 0.2" castshadow="true"/>
    <light name="fill" pos="2 -2 3" dir="-1 1 -1" diffuse="0.3 0.3 0.3" specular="0 0 0" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    <camera name="front" pos="3 0 1.1" xyaxes="0 1 0 -0.2 0 1" mode="trackcom"/>
    <!-- Free-floating base: pelvis + torso as ONE rigid link (paper Fig. 1). Four limbs and the head
         attach directly to it; no link is shared between limbs. -->
    <body name="base" pos="0 0 0.82">
      <freejoint name="root"/>
      <inertial pos="0 0 0.160256" mass="19.5" diaginertia="0.560065 0.475565 0.181867"/>
      <geom name="pelvis_geom" class="col" type="box" size="0.08 0.13 0.07" pos="0 0 0" material="pelvis"/>
      <geom name="torso_geom" class="col" type="box" size="0.09 0.15 0.18" pos="0 0 0.25" material="torso"/>
      <site name="fall_pelvis" class="fall" pos="0 0 -0.07" size="0.012"/>
      <site name="imu" class="fall" pos="0 0 0" size="0.01" rgba="0.1 0.9 0.1 1"/>
      <!-- left leg -->
      <body name="l_hip_yaw_link" pos="0 0.09 -0.1">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.000486 0.000486 0.000486"/>
        <joint name="l_hip_yaw" class="leg" axis="0 0 1" range="-0.6 0.6"/>
        <geom class="vis" type="sphere" size="0.045" pos="0 0 0" material="joint"/>
        <body name="l_hip_roll_link" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000444279 0.00130137 0.00130137"/>
          <joint name="l_hip_roll" class="leg" axis="1 0 0" range="-0.4 0.8"/>
          <geom class="vis" type="capsule" size="0.04" fromto="-0.045 0 0 0.045 0 0" material="joint"/>
          <body name="l_thigh" pos="0 0 0">
            <inertial pos="0 0 -0.16" mass="3.5" diaginertia="0.0355174 0.0355174 0.00506082"/>
            <joint name="l_hip_pitch" class="leg" axis="0 1 0" range="-2.0 0.6"/>
            <geom class="vis" type="capsule" size="0.055" fromto="0 0 -0.03 0 0 -0.29" material="limb"/>
            <body name="l_shank" pos="0 0 -0.32">
              <inertial pos="0 0 -0.14625" mass="2.2" diaginertia="0.0230646 0.0230646 0.00214795"/>
              <joint name="l_knee" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="l_knee_geom" class="col" type="sphere" size="0.05" pos="0 0 0" material="joint"/>
              <geom class="vis" type="capsule" size="0.045" fromto="0 0 -0.04 0 0 -0.29" material="limb"/>
              <site name="fall_l_knee" class="fall" pos="0.05 0 0" size="0.012"/>
              <body name="l_ankle_link" pos="0 0 -0.32">
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.000506303 0.000166909 0.000506303"/>
                <joint name="l_ankle_pitch" class="ankle" axis="0 1 0" range="-1.0 0.8"/>
                <geom class="vis" type="capsule" size="0.03" fromto="0 -0.035 0 0 0.035 0" material="joint"/>
                <body name="l_foot" pos="0 0 0">
                  <inertial pos="0.0166667 0 -0.05875" mass="1.2" fullinertia="0.00168024 0.00458024 0.00538153 0 0.000125 0"/>
                  <joint name="l_ankle_roll" class="ankle" axis="1 0 0" range="-0.4 0.4"/>
                  <geom class="vis" type="capsule" size="0.03" fromto="0 0 -0.005 0 0 -0.05" material="joint"/>
                  <geom name="l_sole" class="col" type="box" size="0.11 0.06 0.015" pos="0.02 0 -0.065" material="foot"/>
                  <site name="contact_l_1" class="contact" pos="0.13 0.06 -0.08" size="0.008"/>
                  <site name="contact_l_2" class="contact" pos="0.13 -0.06 -0.08" size="0.008"/>
                  <site name="contact_l_3" class="contact" pos="-0.09 -0.06 -0.08" size="0.008"/>
                  <site name="contact_l_4" class="contact" pos="-0.09 0.06 -0.08" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- right leg -->
      <body name="r_hip_yaw_link" pos="0 -0.09 -0.1">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.000486 0.000486 0.000486"/>
        <joint name="r_hip_yaw" class="leg" axis="0 0 1" range="-0.6 0.6"/>
        <geom class="vis" type="sphere" size="0.045" pos="0 0 0" material="joint"/>
        <body name="r_hip_roll_link" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.000444279 0.00130137 0.00130137"/>
          <joint name="r_hip_roll" class="leg" axis="1 0 0" range="-0.8 0.4"/>
          <geom class="vis" type="capsule" size="0.04" fromto="-0.045 0 0 0.045 0 0" material="joint"/>
          <body name="r_thigh" pos="0 0 0">
            <inertial pos="0 0 -0.16" mass="3.5" diaginertia="0.0355174 0.0355174 0.00506082"/>
            <joint name="r_hip_pitch" class="leg" axis="0 1 0" range="-2.0 0.6"/>
            <geom class="vis" type="capsule" size="0.055" fromto="0 0 -0.03 0 0 -0.29" material="limb"/>
            <body name="r_shank" pos="0 0 -0.32">
              <inertial pos="0 0 -0.14625" mass="2.2" diaginertia="0.0230646 0.0230646 0.00214795"/>
              <joint name="r_knee" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="r_knee_geom" class="col" type="sphere" size="0.05" pos="0 0 0" material="joint"/>
              <geom class="vis" type="capsule" size="0.045" fromto="0 0 -0.04 0 0 -0.29" material="limb"/>
              <site name="fall_r_knee" class="fall" pos="0.05 0 0" size="0.012"/>
              <body name="r_ankle_link" pos="0 0 -0.32">
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.000506303 0.000166909 0.000506303"/>
                <joint name="r_ankle_pitch" class="ankle" axis="0 1 0" range="-1.0 0.8"/>
                <geom class="vis" type="capsule" size="0.03" fromto="0 -0.035 0 0 0.035 0" material="joint"/>
                <body name="r_foot" pos="0 0 0">
                  <inertial pos="0.0166667 0 -0.05875" mass="1.2" fullinertia="0.00168024 0.00458024 0.00538153 0 0.000125 0"/>
                  <joint name="r_ankle_roll" class="ankle" axis="1 0 0" range="-0.4 0.4"/>
                  <geom class="vis" type="capsule" size="0.03" fromto="0 0 -0.005 0 0 -0.05" material="joint"/>
                  <geom name="r_sole" class="col" type="box" size="0.11 0.06 0.015" pos="0.02 0 -0.065" material="foot"/>
                  <site name="contact_r_1" class="contact" pos="0.13 0.06 -0.08" size="0.008"/>
                  <site name="contact_r_2" class="contact" pos="0.13 -0.06 -0.08" size="0.008"/>
                  <site name="contact_r_3" class="contact" pos="-0.09 -0.06 -0.08" size="0.008"/>
                  <site name="contact_r_4" class="contact" pos="-0.09 0.06 -0.08" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- left arm -->
      <body name="l_shoulder_pitch_link" pos="0 0.19 0.38">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000243 0.000243 0.000243"/>
        <joint name="l_shoulder_pitch" class="arm" axis="0 1 0" range="-3.1 1.2"/>
        <geom class="vis" type="sphere" size="0.045" pos="0 0 0" material="joint"/>
        <body name="l_shoulder_roll_link" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.000170211 0.000506132 0.000506132"/>
          <joint name="l_shoulder_roll" class="arm" axis="1 0 0" range="-0.3 2.6"/>
          <geom class="vis" type="capsule" size="0.035" fromto="-0.04 0 0 0.04 0 0" material="joint"/>
          <body name="l_upper_arm" pos="0 0 0">
            <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.00600754 0.00600754 0.000916114"/>
            <joint name="l_shoulder_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
            <geom class="vis" type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.21" material="limb"/>
            <body name="l_forearm" pos="0 0 -0.24">
              <inertial pos="0 0 -0.105" mass="0.8" diaginertia="0.00341774 0.00341774 0.000468892"/>
              <joint name="l_elbow" class="arm" axis="0 1 0" range="-2.5 0.05"/>
              <geom class="vis" type="capsule" size="0.035" fromto="0 0 -0.02 0 0 -0.19" material="limb"/>
              <body name="l_hand" pos="0 0 -0.22">
                <inertial pos="0 0 -0.04" mass="0.3" diaginertia="0.000192 0.000192 0.000192"/>
                <joint name="l_wrist_yaw" class="small" axis="0 0 1" range="-1.6 1.6"/>
                <geom name="l_hand_geom" class="col" type="sphere" size="0.04" pos="0 0 -0.04" material="skin"/>
                <site name="fall_l_hand" class="fall" pos="0 0 -0.04" size="0.012"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- right arm -->
      <body name="r_shoulder_pitch_link" pos="0 -0.19 0.38">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000243 0.000243 0.000243"/>
        <joint name="r_shoulder_pitch" class="arm" axis="0 1 0" range="-3.1 1.2"/>
        <geom class="vis" type="sphere" size="0.045" pos="0 0 0" material="joint"/>
        <body name="r_shoulder_roll_link" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.000170211 0.000506132 0.000506132"/>
          <joint name="r_shoulder_roll" class="arm" axis="1 0 0" range="-2.6 0.3"/>
          <geom class="vis" type="capsule" size="0.035" fromto="-0.04 0 0 0.04 0 0" material="joint"/>
          <body name="r_upper_arm" pos="0 0 0">
            <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.00600754 0.00600754 0.000916114"/>
            <joint name="r_shoulder_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
            <geom class="vis" type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.21" material="limb"/>
            <body name="r_forearm" pos="0 0 -0.24">
              <inertial pos="0 0 -0.105" mass="0.8" diaginertia="0.00341774 0.00341774 0.000468892"/>
              <joint name="r_elbow" class="arm" axis="0 1 0" range="-2.5 0.05"/>
              <geom class="vis" type="capsule" size="0.035" fromto="0 0 -0.02 0 0 -0.19" material="limb"/>
              <body name="r_hand" pos="0 0 -0.22">
                <inertial pos="0 0 -0.04" mass="0.3" diaginertia="0.000192 0.000192 0.000192"/>
                <joint name="r_wrist_yaw" class="small" axis="0 0 1" range="-1.6 1.6"/>
                <geom name="r_hand_geom" class="col" type="sphere" size="0.04" pos="0 0 -0.04" material="skin"/>
                <site name="fall_r_hand" class="fall" pos="0 0 -0.04" size="0.012"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- head -->
      <body name="head" pos="0 0 0.45">
        <inertial pos="0 0 0.103438" mass="3.2" diaginertia="0.0142914 0.0142914 0.0121107"/>
        <joint name="neck_yaw" class="small" axis="0 0 1" range="-1.2 1.2"/>
        <geom class="vis" type="capsule" size="0.035" fromto="0 0 -0.02 0 0 0.03" material="joint"/>
        <geom name="head_geom" class="col" type="sphere" size="0.1" pos="0 0 0.11" material="skin"/>
        <site name="fall_head" class="fall" pos="0 0 0.21" size="0.012"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="l_hip_yaw" joint="l_hip_yaw" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_hip_roll" joint="l_hip_roll" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_hip_pitch" joint="l_hip_pitch" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_knee" joint="l_knee" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_ankle_pitch" joint="l_ankle_pitch" gear="1" ctrllimited="true" ctrlrange="-100 100"/>
    <motor name="l_ankle_roll" joint="l_ankle_roll" gear="1" ctrllimited="true" ctrlrange="-100 100"/>
    <motor name="r_hip_yaw" joint="r_hip_yaw" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_hip_roll" joint="r_hip_roll" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_hip_pitch" joint="r_hip_pitch" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_knee" joint="r_knee" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_ankle_pitch" joint="r_ankle_pitch" gear="1" ctrllimited="true" ctrlrange="-100 100"/>
    <motor name="r_ankle_roll" joint="r_ankle_roll" gear="1" ctrllimited="true" ctrlrange="-100 100"/>
    <motor name="l_shoulder_pitch" joint="l_shoulder_pitch" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="l_shoulder_roll" joint="l_shoulder_roll" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="l_shoulder_yaw" joint="l_shoulder_yaw" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="l_elbow" joint="l_elbow" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="l_wrist_yaw" joint="l_wrist_yaw" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
    <motor name="r_shoulder_pitch" joint="r_shoulder_pitch" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="r_shoulder_roll" joint="r_shoulder_roll" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="r_shoulder_yaw" joint="r_shoulder_yaw" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="r_elbow" joint="r_elbow" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="r_wrist_yaw" joint="r_wrist_yaw" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
    <motor name="neck_yaw" joint="neck_yaw" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
  </actuator>

  <keyframe>
    <!-- standing: soles flat on the floor (sole bottoms at z = 0), knees slightly bent -->
    <key name="stand" qpos="0 0 0.8072426098 1 0 0 0 0 0 -0.2 0.4 -0.2 0 0 0 -0.2 0.4 -0.2 0 0 0.1 0 -0.3 0 0 -0.1 0 -0.3 0 0"/>
  </keyframe>
</mujoco>
