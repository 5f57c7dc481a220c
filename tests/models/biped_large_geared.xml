<!--
  Test humanoid "large": ~70 kg, ~1.75 m, written for the tests of the part finder, the
  standing start and the scaled gait (jaxsim.control.parts). It differs from the built-in
  humanoid on purpose:
    names      bodies and joints named *_L / *_R in another scheme (no l_foot, l_hand,
               l_shoulder_pitch); the sole sites are contact_ft_L_* / contact_ft_R_*;
    legs       6 dof in another order: hip yaw (z), hip pitch (y), hip roll (x), knee (y),
               ankle pitch (y), ankle roll (x); thigh and shank 0.40 m (built-in 0.32),
               sole 0.26 x 0.14 m (built-in 0.22 x 0.12), 0.09 m below the ankle;
    soles      four corner sites per sole (the sole boxes are collision geoms too, but the
               sites replace their corners);
    arms       5 dof: shoulder pitch (y), roll (x), yaw (z), elbow (y), wrist roll (x); a
               neck pitch joint (y) carries the head;
    actuators  torque motors with gear 100 on the hips and knees and 50 on the ankles
               (ctrl in units of the motor side), gear 1 on the arms and neck;
    start      the keyframe "stand": hip pitch -0.25, knee 0.5, ankle pitch -0.25 rad, soles
               flat on the floor (base height 0.12 + 0.8 cos 0.25 + 0.09 m).
  Inertias: from the geoms (each geom carries its mass).
-->
<mujoco model="biped_large_geared">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" limited="true" damping="0.3" armature="0.08"/>
    <geom condim="3" friction="1 0.005 0.0001" contype="0" conaffinity="0"/>
    <default class="leg">
      <joint damping="0.4" armature="0.12"/>
    </default>
    <default class="arm">
      <joint damping="0.15" armature="0.03"/>
    </default>
    <default class="touch">
      <geom contype="1" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <geom name="floor_plane" type="plane" size="0 0 0.05" contype="1" conaffinity="1"/>
    <body name="trunk" pos="0 0 1.0">
      <freejoint name="trunk_free"/>
      <geom name="pelvis_box" class="touch" type="box" size="0.10 0.16 0.08" mass="10.0"/>
      <geom name="chest_box" class="touch" type="box" size="0.11 0.18 0.22" pos="0 0 0.32" mass="17.5"/>
      <site name="fall_trunk" pos="0 0 -0.08" size="0.01"/>
      <body name="head_L0" pos="0 0 0.56">
        <joint name="neck_nod" axis="0 1 0" range="-0.6 0.6"/>
        <geom name="head_ball" class="touch" type="sphere" size="0.11" pos="0 0 0.13" mass="4.5"/>
        <site name="fall_head" pos="0 0 0.24" size="0.01"/>
      </body>
      <body name="hip1_L" pos="0 0.11 -0.12">
        <joint name="hipZ_L" class="leg" axis="0 0 1" range="-0.6 0.6"/>
        <geom type="sphere" size="0.05" mass="1.0"/>
        <body name="hip2_L">
          <joint name="hipY_L" class="leg" axis="0 1 0" range="-2.0 0.6"/>
          <geom type="sphere" size="0.05" mass="1.0"/>
          <body name="femur_L">
            <joint name="hipX_L" class="leg" axis="1 0 0" range="-0.4 0.8"/>
            <geom type="capsule" size="0.07" fromto="0 0 -0.04 0 0 -0.36" mass="6.0"/>
            <body name="tibia_L" pos="0 0 -0.40">
              <joint name="kneeY_L" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="knee_ball_L" class="touch" type="sphere" size="0.06" mass="0.4"/>
              <geom type="capsule" size="0.055" fromto="0 0 -0.05 0 0 -0.36" mass="3.4"/>
              <site name="fall_knee_L" pos="0.06 0 0" size="0.01"/>
              <body name="talus_L" pos="0 0 -0.40">
                <joint name="ankleY_L" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                <geom type="sphere" size="0.035" mass="0.6"/>
                <body name="sole_link_L">
                  <joint name="ankleX_L" class="leg" axis="1 0 0" range="-0.4 0.4"/>
                  <geom name="sole_box_L" class="touch" type="box" size="0.13 0.07 0.02" pos="0.025 0 -0.07" mass="1.8"/>
                  <site name="contact_ft_L_toe_out" pos="0.155 0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_L_toe_in" pos="0.155 -0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_L_heel_in" pos="-0.105 -0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_L_heel_out" pos="-0.105 0.07 -0.09" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="hip1_R" pos="0 -0.11 -0.12">
        <joint name="hipZ_R" class="leg" axis="0 0 1" range="-0.6 0.6"/>
        <geom type="sphere" size="0.05" mass="1.0"/>
        <body name="hip2_R">
          <joint name="hipY_R" class="leg" axis="0 1 0" range="-2.0 0.6"/>
          <geom type="sphere" size="0.05" mass="1.0"/>
          <body name="femur_R">
            <joint name="hipX_R" class="leg" axis="1 0 0" range="-0.8 0.4"/>
            <geom type="capsule" size="0.07" fromto="0 0 -0.04 0 0 -0.36" mass="6.0"/>
            <body name="tibia_R" pos="0 0 -0.40">
              <joint name="kneeY_R" class="leg" axis="0 1 0" range="-0.05 2.4"/>
              <geom name="knee_ball_R" class="touch" type="sphere" size="0.06" mass="0.4"/>
              <geom type="capsule" size="0.055" fromto="0 0 -0.05 0 0 -0.36" mass="3.4"/>
              <site name="fall_knee_R" pos="0.06 0 0" size="0.01"/>
              <body name="talus_R" pos="0 0 -0.40">
                <joint name="ankleY_R" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                <geom type="sphere" size="0.035" mass="0.6"/>
                <body name="sole_link_R">
                  <joint name="ankleX_R" class="leg" axis="1 0 0" range="-0.4 0.4"/>
                  <geom name="sole_box_R" class="touch" type="box" size="0.13 0.07 0.02" pos="0.025 0 -0.07" mass="1.8"/>
                  <site name="contact_ft_R_toe_in" pos="0.155 0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_R_toe_out" pos="0.155 -0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_R_heel_out" pos="-0.105 -0.07 -0.09" size="0.008"/>
                  <site name="contact_ft_R_heel_in" pos="-0.105 0.07 -0.09" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="scapula_L" pos="0 0.22 0.45">
        <joint name="shoulderY_L" class="arm" axis="0 1 0" range="-3.1 1.2"/>
        <geom type="sphere" size="0.05" mass="0.5"/>
        <body name="shoulder2_L">
          <joint name="shoulderX_L" class="arm" axis="1 0 0" range="-0.3 2.6"/>
          <geom type="sphere" size="0.045" mass="0.5"/>
          <body name="humerus_L">
            <joint name="shoulderZ_L" class="arm" axis="0 0 1" range="-1.6 1.6"/>
            <geom type="capsule" size="0.045" fromto="0 0 -0.03 0 0 -0.25" mass="2.0"/>
            <body name="radius_L" pos="0 0 -0.28">
              <joint name="elbowY_L" class="arm" axis="0 1 0" range="-2.5 0.05"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.02 0 0 -0.23" mass="1.4"/>
              <body name="palm_L" pos="0 0 -0.26">
                <joint name="wristX_L" class="arm" axis="1 0 0" range="-1.0 1.0"/>
                <geom name="palm_ball_L" class="touch" type="sphere" size="0.045" pos="0 0 -0.045" mass="0.5"/>
                <site name="fall_palm_L" pos="0 0 -0.045" size="0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="scapula_R" pos="0 -0.22 0.45">
        <joint name="shoulderY_R" class="arm" axis="0 1 0" range="-3.1 1.2"/>
        <geom type="sphere" size="0.05" mass="0.5"/>
        <body name="shoulder2_R">
          <joint name="shoulderX_R" class="arm" axis="1 0 0" range="-2.6 0.3"/>
          <geom type="sphere" size="0.045" mass="0.5"/>
          <body name="humerus_R">
            <joint name="shoulderZ_R" class="arm" axis="0 0 1" range="-1.6 1.6"/>
            <geom type="capsule" size="0.045" fromto="0 0 -0.03 0 0 -0.25" mass="2.0"/>
            <body name="radius_R" pos="0 0 -0.28">
              <joint name="elbowY_R" class="arm" axis="0 1 0" range="-2.5 0.05"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.02 0 0 -0.23" mass="1.4"/>
              <body name="palm_R" pos="0 0 -0.26">
                <joint name="wristX_R" class="arm" axis="1 0 0" range="-1.0 1.0"/>
                <geom name="palm_ball_R" class="touch" type="sphere" size="0.045" pos="0 0 -0.045" mass="0.5"/>
                <site name="fall_palm_R" pos="0 0 -0.045" size="0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="a_hipZ_L" joint="hipZ_L" gear="100" ctrlrange="-3 3"/>
    <motor name="a_hipY_L" joint="hipY_L" gear="100" ctrlrange="-3 3"/>
    <motor name="a_hipX_L" joint="hipX_L" gear="100" ctrlrange="-3 3"/>
    <motor name="a_kneeY_L" joint="kneeY_L" gear="100" ctrlrange="-3 3"/>
    <motor name="a_ankleY_L" joint="ankleY_L" gear="50" ctrlrange="-4 4"/>
    <motor name="a_ankleX_L" joint="ankleX_L" gear="50" ctrlrange="-4 4"/>
    <motor name="a_hipZ_R" joint="hipZ_R" gear="100" ctrlrange="-3 3"/>
    <motor name="a_hipY_R" joint="hipY_R" gear="100" ctrlrange="-3 3"/>
    <motor name="a_hipX_R" joint="hipX_R" gear="100" ctrlrange="-3 3"/>
    <motor name="a_kneeY_R" joint="kneeY_R" gear="100" ctrlrange="-3 3"/>
    <motor name="a_ankleY_R" joint="ankleY_R" gear="50" ctrlrange="-4 4"/>
    <motor name="a_ankleX_R" joint="ankleX_R" gear="50" ctrlrange="-4 4"/>
    <motor name="a_shoulderY_L" joint="shoulderY_L" ctrlrange="-80 80"/>
    <motor name="a_shoulderX_L" joint="shoulderX_L" ctrlrange="-80 80"/>
    <motor name="a_shoulderZ_L" joint="shoulderZ_L" ctrlrange="-80 80"/>
    <motor name="a_elbowY_L" joint="elbowY_L" ctrlrange="-80 80"/>
    <motor name="a_wristX_L" joint="wristX_L" ctrlrange="-20 20"/>
    <motor name="a_shoulderY_R" joint="shoulderY_R" ctrlrange="-80 80"/>
    <motor name="a_shoulderX_R" joint="shoulderX_R" ctrlrange="-80 80"/>
    <motor name="a_shoulderZ_R" joint="shoulderZ_R" ctrlrange="-80 80"/>
    <motor name="a_elbowY_R" joint="elbowY_R" ctrlrange="-80 80"/>
    <motor name="a_wristX_R" joint="wristX_R" ctrlrange="-20 20"/>
    <motor name="a_neck_nod" joint="neck_nod" ctrlrange="-20 20"/>
  </actuator>
  <keyframe>
    <!-- qpos: trunk free (7), neck, left leg (6), right leg (6), left arm (5), right arm (5) -->
    <key name="stand" qpos="0 0 0.9851299373685158 1 0 0 0  0  0 -0.25 0 0.5 -0.25 0  0 -0.25 0 0.5 -0.25 0  0 0.1 0 -0.3 0  0 -0.1 0 -0.3 0"/>
  </keyframe>
</mujoco>
