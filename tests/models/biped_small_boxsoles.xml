<!--
  Test humanoid "small": ~30 kg, ~1.2 m, written for the tests of the part finder, the
  standing-pose search and the scaled gait (jaxsim.control.parts). It differs from the
  built-in humanoid on purpose:
    names      no l_foot / contact_* / l_shoulder_pitch: bodies and joints are named
               left_* / right_* in another scheme;
    legs       6 dof in another order: hip roll (x), hip yaw (z), hip pitch (y), knee (y),
               ankle roll (x), ankle pitch (y); thigh and shank 0.26 m (built-in 0.32),
               sole 0.18 x 0.10 m (built-in 0.22 x 0.12), 0.06 m below the ankle;
    soles      box geoms only, no contact sites (their bottom corners are the sole points);
    arms       3 dof: shoulder roll (x), shoulder pitch (y), elbow (y); no wrist, no neck;
               the hand is the forearm (leaf body) with a sphere at its end;
    start      no keyframe: the reference pose has straight legs and the base 0.66 m up
               (soles 0.02 m above the floor): the standing pose must be computed.
  Inertias: from the geoms (each geom carries its mass). Torque motors, gear 1.
-->
<mujoco model="biped_small_boxsoles">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" limited="true" damping="0.2" armature="0.04"/>
    <geom condim="3" friction="1 0.005 0.0001" contype="0" conaffinity="0"/>
    <default class="leg">
      <joint damping="0.25" armature="0.06"/>
    </default>
    <default class="arm">
      <joint damping="0.08" armature="0.015"/>
    </default>
    <default class="touch">
      <geom contype="1" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 0.05" contype="1" conaffinity="1"/>
    <body name="pelvis" pos="0 0 0.68">
      <freejoint name="floating"/>
      <geom name="hip_block" class="touch" type="box" size="0.07 0.11 0.06" mass="6.0"/>
      <geom name="chest" class="touch" type="box" size="0.08 0.13 0.15" pos="0 0 0.22" mass="8.8"/>
      <geom name="skull" class="touch" type="sphere" size="0.08" pos="0 0 0.47" mass="1.0"/>
      <site name="fall_pelvis" pos="0 0 -0.06" size="0.01"/>
      <site name="fall_skull" pos="0 0 0.55" size="0.01"/>
      <body name="left_hip_a" pos="0 0.075 -0.08">
        <joint name="left_hip_abduct" class="leg" axis="1 0 0" range="-0.4 0.8"/>
        <geom type="sphere" size="0.035" mass="0.4"/>
        <body name="left_hip_b">
          <joint name="left_hip_twist" class="leg" axis="0 0 1" range="-0.6 0.6"/>
          <geom type="sphere" size="0.03" mass="0.4"/>
          <body name="left_upper_leg">
            <joint name="left_hip_flex" class="leg" axis="0 1 0" range="-2.0 0.6"/>
            <geom type="capsule" size="0.045" fromto="0 0 -0.02 0 0 -0.24" mass="2.2"/>
            <body name="left_lower_leg" pos="0 0 -0.26">
              <joint name="left_knee_flex" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="left_kneecap" class="touch" type="sphere" size="0.04" mass="0.3"/>
              <geom type="capsule" size="0.035" fromto="0 0 -0.03 0 0 -0.23" mass="1.1"/>
              <site name="fall_left_knee" pos="0.04 0 0" size="0.01"/>
              <body name="left_ankle_a" pos="0 0 -0.26">
                <joint name="left_ankle_tilt" class="leg" axis="1 0 0" range="-0.4 0.4"/>
                <geom type="sphere" size="0.025" mass="0.3"/>
                <body name="left_ankle_b">
                  <joint name="left_ankle_flex" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                  <geom name="left_plate" class="touch" type="box" size="0.09 0.05 0.012" pos="0.015 0 -0.048" mass="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_a" pos="0 -0.075 -0.08">
        <joint name="right_hip_abduct" class="leg" axis="1 0 0" range="-0.8 0.4"/>
        <geom type="sphere" size="0.035" mass="0.4"/>
        <body name="right_hip_b">
          <joint name="right_hip_twist" class="leg" axis="0 0 1" range="-0.6 0.6"/>
          <geom type="sphere" size="0.03" mass="0.4"/>
          <body name="right_upper_leg">
            <joint name="right_hip_flex" class="leg" axis="0 1 0" range="-2.0 0.6"/>
            <geom type="capsule" size="0.045" fromto="0 0 -0.02 0 0 -0.24" mass="2.2"/>
            <body name="right_lower_leg" pos="0 0 -0.26">
              <joint name="right_knee_flex" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="right_kneecap" class="touch" type="sphere" size="0.04" mass="0.3"/>
              <geom type="capsule" size="0.035" fromto="0 0 -0.03 0 0 -0.23" mass="1.1"/>
              <site name="fall_right_knee" pos="0.04 0 0" size="0.01"/>
              <body name="right_ankle_a" pos="0 0 -0.26">
                <joint name="right_ankle_tilt" class="leg" axis="1 0 0" range="-0.4 0.4"/>
                <geom type="sphere" size="0.025" mass="0.3"/>
                <body name="right_ankle_b">
                  <joint name="right_ankle_flex" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                  <geom name="right_plate" class="touch" type="box" size="0.09 0.05 0.012" pos="0.015 0 -0.048" mass="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="left_clavicle" pos="0 0.16 0.31">
        <joint name="left_arm_out" class="arm" axis="1 0 0" range="-0.3 2.6"/>
        <geom type="sphere" size="0.03" mass="0.2"/>
        <body name="left_upper_arm">
          <joint name="left_arm_swing" class="arm" axis="0 1 0" range="-3.1 1.2"/>
          <geom type="capsule" size="0.03" fromto="0 0 -0.02 0 0 -0.18" mass="0.8"/>
          <body name="left_lower_arm" pos="0 0 -0.2">
            <joint name="left_elbow_flex" class="arm" axis="0 1 0" range="-2.5 0.05"/>
            <geom type="capsule" size="0.025" fromto="0 0 -0.02 0 0 -0.15" mass="0.45"/>
            <geom name="left_fist" class="touch" type="sphere" size="0.035" pos="0 0 -0.19" mass="0.15"/>
            <site name="fall_left_fist" pos="0 0 -0.19" size="0.01"/>
          </body>
        </body>
      </body>
      <body name="right_clavicle" pos="0 -0.16 0.31">
        <joint name="right_arm_out" class="arm" axis="1 0 0" range="-2.6 0.3"/>
        <geom type="sphere" size="0.03" mass="0.2"/>
        <body name="right_upper_arm">
          <joint name="right_arm_swing" class="arm" axis="0 1 0" range="-3.1 1.2"/>
          <geom type="capsule" size="0.03" fromto="0 0 -0.02 0 0 -0.18" mass="0.8"/>
          <body name="right_lower_arm" pos="0 0 -0.2">
            <joint name="right_elbow_flex" class="arm" axis="0 1 0" range="-2.5 0.05"/>
            <geom type="capsule" size="0.025" fromto="0 0 -0.02 0 0 -0.15" mass="0.45"/>
            <geom name="right_fist" class="touch" type="sphere" size="0.035" pos="0 0 -0.19" mass="0.15"/>
            <site name="fall_right_fist" pos="0 0 -0.19" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_left_hip_abduct" joint="left_hip_abduct" ctrlrange="-90 90"/>
    <motor name="m_left_hip_twist" joint="left_hip_twist" ctrlrange="-90 90"/>
    <motor name="m_left_hip_flex" joint="left_hip_flex" ctrlrange="-90 90"/>
    <motor name="m_left_knee_flex" joint="left_knee_flex" ctrlrange="-90 90"/>
    <motor name="m_left_ankle_tilt" joint="left_ankle_tilt" ctrlrange="-60 60"/>
    <motor name="m_left_ankle_flex" joint="left_ankle_flex" ctrlrange="-60 60"/>
    <motor name="m_right_hip_abduct" joint="right_hip_abduct" ctrlrange="-90 90"/>
    <motor name="m_right_hip_twist" joint="right_hip_twist" ctrlrange="-90 90"/>
    <motor name="m_right_hip_flex" joint="right_hip_flex" ctrlrange="-90 90"/>
    <motor name="m_right_knee_flex" joint="right_knee_flex" ctrlrange="-90 90"/>
    <motor name="m_right_ankle_tilt" joint="right_ankle_tilt" ctrlrange="-60 60"/>
    <motor name="m_right_ankle_flex" joint="right_ankle_flex" ctrlrange="-60 60"/>
    <motor name="m_left_arm_out" joint="left_arm_out" ctrlrange="-25 25"/>
    <motor name="m_left_arm_swing" joint="left_arm_swing" ctrlrange="-25 25"/>
    <motor name="m_left_elbow_flex" joint="left_elbow_flex" ctrlrange="-25 25"/>
    <motor name="m_right_arm_out" joint="right_arm_out" ctrlrange="-25 25"/>
    <motor name="m_right_arm_swing" joint="right_arm_swing" ctrlrange="-25 25"/>
    <motor name="m_right_elbow_flex" joint="right_elbow_flex" ctrlrange="-25 25"/>
  </actuator>
</mujoco>
