<mujoco model="biped_small_position_servos">
  <compiler angle="radian"/>

  <option timestep="0.001">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <joint armature="0.04" damping="0.2" limited="true"/>
    <geom contype="0" conaffinity="0"/>
    <default class="leg">
      <joint armature="0.06" damping="0.25"/>
    </default>
    <default class="arm">
      <joint armature="0.015" damping="0.08"/>
    </default>
    <default class="touch">
      <geom contype="1"/>
    </default>
  </default>

  <worldbody>
    <geom name="ground" size="0 0 0.05" type="plane" contype="1" conaffinity="1"/>
    <body name="pelvis" pos="0 0 0.68">
      <joint name="floating" type="free" armature="0" damping="0"/>
      <geom name="hip_block" class="touch" size="0.07 0.11 0.06" type="box" mass="6"/>
      <geom name="chest" class="touch" size="0.08 0.13 0.15" pos="0 0 0.22" type="box" mass="8.8"/>
      <geom name="skull" class="touch" size="0.08" pos="0 0 0.47" mass="1"/>
      <site name="fall_pelvis" size="0.01" pos="0 0 -0.06"/>
      <site name="fall_skull" size="0.01" pos="0 0 0.55"/>
      <body name="left_hip_a" pos="0 0.075 -0.08">
        <joint name="left_hip_abduct" class="leg" range="-0.4 0.8" axis="1 0 0"/>
        <geom size="0.035" mass="0.4"/>
        <body name="left_hip_b">
          <joint name="left_hip_twist" class="leg" range="-0.6 0.6"/>
          <geom size="0.03" mass="0.4"/>
          <body name="left_upper_leg">
            <joint name="left_hip_flex" class="leg" range="-2 0.6" axis="0 1 0"/>
            <geom size="0.045 0.11" pos="0 0 -0.13" type="capsule" mass="2.2"/>
            <body name="left_lower_leg" pos="0 0 -0.26">
              <joint name="left_knee_flex" class="leg" range="-0.05 2.4" axis="0 1 0"/>
              <geom name="left_kneecap" class="touch" size="0.04" mass="0.3"/>
              <geom size="0.035 0.1" pos="0 0 -0.13" type="capsule" mass="1.1"/>
              <site name="fall_left_knee" size="0.01" pos="0.04 0 0"/>
              <body name="left_ankle_a" pos="0 0 -0.26">
                <joint name="left_ankle_tilt" class="leg" range="-0.4 0.4" axis="1 0 0"/>
                <geom size="0.025" mass="0.3"/>
                <body name="left_ankle_b">
                  <joint name="left_ankle_flex" class="leg" range="-1 0.8" axis="0 1 0"/>
                  <geom name="left_plate" class="touch" size="0.09 0.05 0.012" pos="0.015 0 -0.048" type="box" mass="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_a" pos="0 -0.075 -0.08">
        <joint name="right_hip_abduct" class="leg" range="-0.8 0.4" axis="1 0 0"/>
        <geom size="0.035" mass="0.4"/>
        <body name="right_hip_b">
          <joint name="right_hip_twist" class="leg" range="-0.6 0.6"/>
          <geom size="0.03" mass="0.4"/>
          <body name="right_upper_leg">
            <joint name="right_hip_flex" class="leg" range="-2 0.6" axis="0 1 0"/>
            <geom size="0.045 0.11" pos="0 0 -0.13" type="capsule" mass="2.2"/>
            <body name="right_lower_leg" pos="0 0 -0.26">
              <joint name="right_knee_flex" class="leg" range="-0.05 2.4" axis="0 1 0"/>
              <geom name="right_kneecap" class="touch" size="0.04" mass="0.3"/>
              <geom size="0.035 0.1" pos="0 0 -0.13" type="capsule" mass="1.1"/>
              <site name="fall_right_knee" size="0.01" pos="0.04 0 0"/>
              <body name="right_ankle_a" pos="0 0 -0.26">
                <joint name="right_ankle_tilt" class="leg" range="-0.4 0.4" axis="1 0 0"/>
                <geom size="0.025" mass="0.3"/>
                <body name="right_ankle_b">
                  <joint name="right_ankle_flex" class="leg" range="-1 0.8" axis="0 1 0"/>
                  <geom name="right_plate" class="touch" size="0.09 0.05 0.012" pos="0.015 0 -0.048" type="box" mass="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="left_clavicle" pos="0 0.16 0.31">
        <joint name="left_arm_out" class="arm" range="-0.3 2.6" axis="1 0 0"/>
        <geom size="0.03" mass="0.2"/>
        <body name="left_upper_arm">
          <joint name="left_arm_swing" class="arm" range="-3.1 1.2" axis="0 1 0"/>
          <geom size="0.03 0.08" pos="0 0 -0.1" type="capsule" mass="0.8"/>
          <body name="left_lower_arm" pos="0 0 -0.2">
            <joint name="left_elbow_flex" class="arm" range="-2.5 0.05" axis="0 1 0"/>
            <geom size="0.025 0.065" pos="0 0 -0.085" type="capsule" mass="0.45"/>
            <geom name="left_fist" class="touch" size="0.035" pos="0 0 -0.19" mass="0.15"/>
            <site name="fall_left_fist" size="0.01" pos="0 0 -0.19"/>
          </body>
        </body>
      </body>
      <body name="right_clavicle" pos="0 -0.16 0.31">
        <joint name="right_arm_out" class="arm" range="-2.6 0.3" axis="1 0 0"/>
        <geom size="0.03" mass="0.2"/>
        <body name="right_upper_arm">
          <joint name="right_arm_swing" class="arm" range="-3.1 1.2" axis="0 1 0"/>
          <geom size="0.03 0.08" pos="0 0 -0.1" type="capsule" mass="0.8"/>
          <body name="right_lower_arm" pos="0 0 -0.2">
            <joint name="right_elbow_flex" class="arm" range="-2.5 0.05" axis="0 1 0"/>
            <geom size="0.025 0.065" pos="0 0 -0.085" type="capsule" mass="0.45"/>
            <geom name="right_fist" class="touch" size="0.035" pos="0 0 -0.19" mass="0.15"/>
            <site name="fall_right_fist" size="0.01" pos="0 0 -0.19"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="m_left_hip_abduct" joint="left_hip_abduct" ctrlrange="-0.4 0.8" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_left_hip_twist" joint="left_hip_twist" ctrlrange="-0.6 0.6" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_left_hip_flex" joint="left_hip_flex" ctrlrange="-2 0.6" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_left_knee_flex" joint="left_knee_flex" ctrlrange="-0.05 2.4" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_left_ankle_tilt" joint="left_ankle_tilt" ctrlrange="-0.4 0.4" ctrllimited="true" forcelimited="true" forcerange="-60 60" input="pos" biastype="affine" gainprm="120" biasprm="0 -120 -3"/>
    <general name="m_left_ankle_flex" joint="left_ankle_flex" ctrlrange="-1 0.8" ctrllimited="true" forcelimited="true" forcerange="-60 60" input="pos" biastype="affine" gainprm="120" biasprm="0 -120 -3"/>
    <general name="m_right_hip_abduct" joint="right_hip_abduct" ctrlrange="-0.8 0.4" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_right_hip_twist" joint="right_hip_twist" ctrlrange="-0.6 0.6" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_right_hip_flex" joint="right_hip_flex" ctrlrange="-2 0.6" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_right_knee_flex" joint="right_knee_flex" ctrlrange="-0.05 2.4" ctrllimited="true" forcelimited="true" forcerange="-90 90" input="pos" biastype="affine" gainprm="180" biasprm="0 -180 -4.5"/>
    <general name="m_right_ankle_tilt" joint="right_ankle_tilt" ctrlrange="-0.4 0.4" ctrllimited="true" forcelimited="true" forcerange="-60 60" input="pos" biastype="affine" gainprm="120" biasprm="0 -120 -3"/>
    <general name="m_right_ankle_flex" joint="right_ankle_flex" ctrlrange="-1 0.8" ctrllimited="true" forcelimited="true" forcerange="-60 60" input="pos" biastype="affine" gainprm="120" biasprm="0 -120 -3"/>
    <general name="m_left_arm_out" joint="left_arm_out" ctrlrange="-0.3 2.6" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
    <general name="m_left_arm_swing" joint="left_arm_swing" ctrlrange="-3.1 1.2" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
    <general name="m_left_elbow_flex" joint="left_elbow_flex" ctrlrange="-2.5 0.05" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
    <general name="m_right_arm_out" joint="right_arm_out" ctrlrange="-2.6 0.3" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
    <general name="m_right_arm_swing" joint="right_arm_swing" ctrlrange="-3.1 1.2" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
    <general name="m_right_elbow_flex" joint="right_elbow_flex" ctrlrange="-2.5 0.05" ctrllimited="true" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="50" biasprm="0 -50 -1.25"/>
  </actuator>
</mujoco>
