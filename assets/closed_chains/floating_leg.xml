<!-- A floating torso with a leg whose knee is driven by a parallel rod (hip-mounted hinge,
     ball at its end) pinned to the shin by a connect; two arms whose hands are welded
     together (sites with rotated frames, torquescale 0.5); a tail whose twist tendon follows
     its bend tendon through a quadratic (with a joint coupling on the twist's joint: a
     coupling inside a closure), and an elbow held by a one-tendon equality. -->
<mujoco><option timestep="0.002"><flag contact="disable"/></option>
  <worldbody>
    <body name="torso" pos="0 0 1"><freejoint/><geom type="box" size=".1 .15 .2" mass="6"/>
      <body name="thigh" pos="0 0 -.2">
        <joint name="hip" axis="0 1 0" damping="0.2" stiffness="2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -.4" size=".04" mass="2"/>
        <body name="shin" pos="0 0 -.4">
          <joint name="knee" axis="0 1 0" damping="0.1"/>
          <geom type="capsule" fromto="0 0 0 .05 0 -.4" size=".035" mass="1.5"/>
        </body>
      </body>
      <body name="rod" pos=".06 .05 -.2">
        <joint name="rod_hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 .03 0 -.35" size=".015" mass=".3"/>
        <body name="rod_end" pos=".03 0 -.35">
          <joint name="rod_ball" type="ball"/>
          <geom type="capsule" fromto="0 0 0 -.01 0 -.1" size=".01" mass=".1"/>
        </body>
      </body>
      <body name="arm_a" pos="0 .2 .1">
        <joint name="shoulder_a" type="ball"/>
        <geom type="capsule" fromto="0 0 0 .2 0 -.1" size=".02" mass=".4"/>
        <body name="forearm_a" pos=".2 0 -.1">
          <joint name="elbow_a" axis="0 0 1"/>
          <joint name="elbow_a2" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 .15 -.2 0" size=".02" mass=".3"/>
          <site name="hand_a" pos=".15 -.2 0" quat="0.8 0.2 0.4 0.4"/>
        </body>
      </body>
      <body name="arm_b" pos="0 -.2 .1">
        <joint name="shoulder_b" type="ball"/>
        <geom type="capsule" fromto="0 0 0 .2 0 -.1" size=".02" mass=".4"/>
        <body name="forearm_b" pos=".2 0 -.1">
          <joint name="elbow_b" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 .15 .2 0" size=".02" mass=".3"/>
          <site name="hand_b" pos=".15 .2 0" quat="0.8 0.2 0.4 0.4"/>
        </body>
      </body>
      <body name="tail1" pos="-.1 0 0">
        <joint name="t1" axis="0 1 0" damping=".05"/>
        <geom type="capsule" fromto="0 0 0 -.2 0 0" size=".02" mass=".2"/>
        <body name="tail2" pos="-.2 0 0">
          <joint name="t2" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 -.2 0 0" size=".02" mass=".2"/>
          <body name="tail3" pos="-.2 0 0">
            <joint name="t3" axis="0 0 1"/>
            <geom type="capsule" fromto="0 0 0 -.2 0 0" size=".02" mass=".2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="tail_bend"><joint joint="t1" coef="1"/><joint joint="t2" coef=".5"/></fixed>
    <fixed name="tail_twist"><joint joint="t3" coef="1"/><joint joint="t2" coef="-.3"/></fixed>
    <fixed name="elbow"><joint joint="elbow_a2" coef="1"/></fixed>
  </tendon>
  <equality>
    <connect name="knee_linkage" body1="rod_end" body2="shin" anchor="-.01 0 -.1"/>
    <weld name="hands" site1="hand_a" site2="hand_b" torquescale="0.5"/>
    <tendon name="tail_coupling" tendon1="tail_twist" tendon2="tail_bend" polycoef="0 .8 .6 0 0"/>
    <tendon name="elbow_held" tendon1="elbow"/>
    <joint name="tail_tip_follows" joint1="t3" joint2="t1" polycoef="0 .5 .2 0 0"/>
  </equality>
</mujoco>
