<!-- A planar crank-rocker four-bar (Grashof: 0.15 + 0.5 < 0.45 + 0.4): ground pivots at x = 0
     and x = 0.5, the rocker's tip pinned to the second one by a connect. All hinges turn
     about y, so the connect's y row is identically zero: three rows, two independent. -->
<mujoco><option timestep="0.002"><flag contact="disable"/></option>
  <worldbody>
    <body name="crank">
      <joint name="crank" axis="0 1 0" damping="0.02"/>
      <geom type="capsule" fromto="0 0 0 0 0 .15" size=".015" mass=".3"/>
      <body name="coupler" pos="0 0 .15">
        <joint name="coupler" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 .38493 0 .23309" size=".015" mass=".8"/>
        <body name="rocker" pos=".38493 0 .23309">
          <joint name="rocker" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 .11507 0 -.38309" size=".015" mass=".6"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect name="pin" body1="rocker" body2="world" anchor=".11507 0 -.38309"/>
  </equality>
</mujoco>
